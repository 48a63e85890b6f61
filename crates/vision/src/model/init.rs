//! How a model's layers start: the setting `init`.
//!
//! The paper's harness is PyTorch, so its models start from PyTorch's `reset_parameters`; tch's own
//! layer defaults differ (Kaiming-uniform with the ReLU gain, conv bias 0, BatchNorm weight U(0, 1)),
//! and the initial scale of the features shapes the scale they learn, which sets every raw-σ number.
//! Every layer of every model is therefore built here, under an explicit [`InitScheme`]:
//!
//! | layer | [`InitScheme::Pytorch`] (default) | [`InitScheme::Torchvision`] (ResNet only) | [`InitScheme::Tch`] |
//! |---|---|---|---|
//! | Conv2d weight | U(±1/√fan_in) | N(0, 2/fan_out) | U(±√6/√fan_in) |
//! | Conv2d bias | U(±1/√fan_in) | U(±1/√fan_in) | 0 |
//! | Linear weight | U(±1/√fan_in) | U(±1/√fan_in) | U(±√6/√fan_in) |
//! | Linear bias | U(±1/√fan_in) | U(±1/√fan_in) | U(±1/√fan_in) |
//! | BatchNorm weight, bias | 1, 0 | 1, 0 | U(0, 1), 0 |
//!
//! PyTorch's weight bound is `kaiming_uniform_(a = √5)`: gain √(2/(1+5)) = 1/√3, bound
//! √3·gain/√fan_in = 1/√fan_in. Torchvision's ResNet re-initialises only the convolution weights
//! (`kaiming_normal_(mode = "fan_out", nonlinearity = "relu")`), so a conv bias keeps PyTorch's.
//! fan_in = in_channels·k² (conv) or in_features (linear); fan_out = out_channels·k².
//! BatchNorm everywhere: running mean 0, running var 1, momentum 0.1, eps 1e-5 (PyTorch's).

use std::sync::{Mutex, MutexGuard};

use tch::nn;

/// libtorch's global generator, which every layer initialisation (and `Tensor::randn` and its
/// kin) draws from. A model is reproducible from its seed only if nothing else draws between the
/// seeding and its last initial weight, so within one process (a test binary runs its tests side
/// by side; a notebook may train in threads) every draw from the global generator holds this lock:
/// [`seed_global_generator`] seeds and returns the guard, [`lock_global_generator`] draws unseeded.
static GLOBAL_GENERATOR: Mutex<()> = Mutex::new(());

/// Hold libtorch's global generator (see [`GLOBAL_GENERATOR`]) until the guard drops.
pub fn lock_global_generator() -> MutexGuard<'static, ()> {
    // A panic while held (a failed test) leaves the generator as usable as before.
    GLOBAL_GENERATOR
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Hold libtorch's global generator and seed it: draws made while the guard lives are
/// determined by `seed` alone.
pub fn seed_global_generator(seed: i64) -> MutexGuard<'static, ()> {
    let guard = lock_global_generator();
    tch::manual_seed(seed);
    guard
}

ecnp_core::closed_set! {
    /// The initialisation of every layer (see the module table).
    #[derive(Default)]
    pub enum InitScheme: "init" {
        /// PyTorch 2.x `reset_parameters` of Conv2d, Linear and BatchNorm: what the paper's models
        /// started from.
        #[default]
        Pytorch => "pytorch",
        /// torchvision's ResNet: convolution weights Kaiming-normal (fan_out, ReLU), the rest as PyTorch.
        Torchvision => "torchvision",
        /// tch 0.26's layer defaults (what this project used before it matched PyTorch).
        Tch => "tch",
    }
}

/// The bound `1/√fan_in` of PyTorch's uniform weight and bias initialisation.
pub fn pytorch_bound(fan_in: i64) -> f64 {
    1.0 / (fan_in as f64).sqrt()
}

fn uniform(bound: f64) -> nn::Init {
    nn::Init::Uniform {
        lo: -bound,
        up: bound,
    }
}

/// A 2-D convolution `in → out`, `k×k`, with `stride` and padding `k/2`.
pub fn conv2d(
    p: nn::Path,
    i: i64,
    o: i64,
    k: i64,
    stride: i64,
    bias: bool,
    scheme: InitScheme,
) -> nn::Conv2D {
    conv2d_padded(p, i, o, k, stride, k / 2, bias, scheme)
}

/// A transformer's patch embedding: a `patch × patch` convolution `in → out` of stride `patch`,
/// unpadded, with bias (each patch one token).
pub fn patch_embedding(p: nn::Path, i: i64, o: i64, patch: i64, scheme: InitScheme) -> nn::Conv2D {
    conv2d_padded(p, i, o, patch, patch, 0, true, scheme)
}

// Eight settings of one layer, each named where it is called.
#[allow(clippy::too_many_arguments)]
fn conv2d_padded(
    p: nn::Path,
    i: i64,
    o: i64,
    k: i64,
    stride: i64,
    padding: i64,
    bias: bool,
    scheme: InitScheme,
) -> nn::Conv2D {
    let fan_in = i * k * k;
    let (ws_init, bs_init) = match scheme {
        InitScheme::Pytorch => (
            uniform(pytorch_bound(fan_in)),
            uniform(pytorch_bound(fan_in)),
        ),
        InitScheme::Torchvision => {
            let std = (2.0 / (o * k * k) as f64).sqrt();
            (
                nn::Init::Randn {
                    mean: 0.0,
                    stdev: std,
                },
                uniform(pytorch_bound(fan_in)),
            )
        }
        InitScheme::Tch => (nn::init::DEFAULT_KAIMING_UNIFORM, nn::Init::Const(0.0)),
    };
    let cfg = nn::ConvConfig {
        stride,
        padding,
        bias,
        ws_init,
        bs_init,
        ..Default::default()
    };
    nn::conv2d(p, i, o, k, cfg)
}

/// A linear layer `in → out` with bias.
pub fn linear(p: nn::Path, i: i64, o: i64, scheme: InitScheme) -> nn::Linear {
    let ws_init = match scheme {
        InitScheme::Pytorch | InitScheme::Torchvision => uniform(pytorch_bound(i)),
        InitScheme::Tch => nn::init::DEFAULT_KAIMING_UNIFORM,
    };
    // Every scheme's bias is U(±1/√fan_in) (tch's default agrees with PyTorch here).
    let cfg = nn::LinearConfig {
        ws_init,
        bs_init: Some(uniform(pytorch_bound(i))),
        bias: true,
    };
    nn::linear(p, i, o, cfg)
}

/// BatchNorm's eps (PyTorch's default).
pub const BN_EPS: f64 = 1e-5;

fn batch_norm_config(scheme: InitScheme) -> nn::BatchNormConfig {
    let ws_init = match scheme {
        InitScheme::Pytorch | InitScheme::Torchvision => nn::Init::Const(1.0),
        InitScheme::Tch => nn::Init::Uniform { lo: 0.0, up: 1.0 },
    };
    nn::BatchNormConfig {
        eps: BN_EPS,
        momentum: 0.1,
        affine: true,
        ws_init,
        bs_init: nn::Init::Const(0.0),
        ..Default::default()
    }
}

/// BatchNorm over `[N, C]` features.
pub fn batch_norm1d(p: nn::Path, c: i64, scheme: InitScheme) -> nn::BatchNorm {
    nn::batch_norm1d(p, c, batch_norm_config(scheme))
}

/// BatchNorm over `[N, C, H, W]` feature maps.
pub fn batch_norm2d(p: nn::Path, c: i64, scheme: InitScheme) -> nn::BatchNorm {
    nn::batch_norm2d(p, c, batch_norm_config(scheme))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind, Tensor};

    fn stats(t: &Tensor) -> (f64, f64, f64) {
        let t = t.detach().to_kind(Kind::Double);
        (
            t.abs().max().double_value(&[]),
            t.std(true).double_value(&[]),
            t.mean(Kind::Double).double_value(&[]),
        )
    }

    #[test]
    fn pytorch_scheme_follows_reset_parameters() {
        let _rng = seed_global_generator(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = conv2d(&vs.root() / "c", 64, 128, 3, 1, true, InitScheme::Pytorch);
        let lin = linear(&vs.root() / "l", 512, 256, InitScheme::Pytorch);
        let bn = batch_norm2d(&vs.root() / "b", 32, InitScheme::Pytorch);
        for (w, fan_in) in [
            (&conv.ws, 576),
            (conv.bs.as_ref().unwrap(), 576),
            (&lin.ws, 512),
            (lin.bs.as_ref().unwrap(), 512),
        ] {
            let bound = pytorch_bound(fan_in);
            let (max, std, _) = stats(w);
            assert!(max <= bound, "max {max} > bound {bound}");
            let want = bound / 3f64.sqrt();
            // The 128- and 256-element biases are small samples: 10% there, 2% on the weights.
            let tol = if w.numel() < 1000 { 0.10 } else { 0.02 };
            assert!(
                (std / want - 1.0).abs() < tol,
                "std {std} vs {want} ({} values)",
                w.numel()
            );
        }
        assert!(
            bn.ws
                .as_ref()
                .unwrap()
                .equal(&Tensor::ones([32], (Kind::Float, Device::Cpu)))
        );
        assert!(
            bn.bs
                .as_ref()
                .unwrap()
                .equal(&Tensor::zeros([32], (Kind::Float, Device::Cpu)))
        );
        assert!(
            bn.running_var
                .equal(&Tensor::ones([32], (Kind::Float, Device::Cpu)))
        );
    }

    #[test]
    fn torchvision_and_tch_schemes_differ_where_documented() {
        let _rng = seed_global_generator(2);
        let vs = nn::VarStore::new(Device::Cpu);
        let tv = conv2d(
            &vs.root() / "tv",
            64,
            128,
            3,
            1,
            false,
            InitScheme::Torchvision,
        );
        let (_, std, mean) = stats(&tv.ws);
        let want = (2.0f64 / (128.0 * 9.0)).sqrt();
        assert!(
            (std / want - 1.0).abs() < 0.02 && mean.abs() < 0.05 * want,
            "std {std} vs {want}, mean {mean}"
        );
        let t = conv2d(&vs.root() / "t", 64, 128, 3, 1, true, InitScheme::Tch);
        let (max, _, _) = stats(&t.ws);
        assert!(
            max > pytorch_bound(576) * 2.0,
            "tch's bound is √6 times PyTorch's, got max {max}"
        );
        assert_eq!(stats(t.bs.as_ref().unwrap()).0, 0.0);
        let bn = batch_norm1d(&vs.root() / "bn", 64, InitScheme::Tch);
        assert!(
            !bn.ws
                .as_ref()
                .unwrap()
                .equal(&Tensor::ones([64], (Kind::Float, Device::Cpu)))
        );
        assert_eq!("tch".parse::<InitScheme>(), Ok(InitScheme::Tch));
        assert!(
            "kaiming"
                .parse::<InitScheme>()
                .unwrap_err()
                .to_string()
                .contains("expected one of: pytorch, torchvision, tch")
        );
    }
}
