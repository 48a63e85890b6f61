// Shared by the build scripts of the crates whose binaries and tests load libmujoco (included with
// `include!`): the folder mujoco-rs linked against (MUJOCO_DYNAMIC_LINK_DIR, set by the Makefile)
// goes into the rpath, so binaries run without LD_LIBRARY_PATH.
fn link_libmujoco() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
