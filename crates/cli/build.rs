include!("../../build-support/torch_rpath.rs");

fn main() {
    link_libtorch();
}
