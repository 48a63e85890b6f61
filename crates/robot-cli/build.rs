include!("../../build-support/mujoco_rpath.rs");

fn main() {
    link_libmujoco();
}
