include!("../../build-support/torch_rpath.rs");

// The robot launcher looks for libmujoco where the build found it (MUJOCO_DYNAMIC_LINK_DIR, read
// with `option_env!`); the tests load libtorch.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    link_libtorch();
}
