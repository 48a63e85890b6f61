// Shared by the build scripts of the crates whose binaries and tests load libtorch (included with
// `include!`). torch-sys reports the libtorch it linked as DEP_TCH_LIBTORCH_LIB; we add that folder
// to the rpath so binaries run without LD_LIBRARY_PATH, and keep libtorch_cuda linked where it
// exists so that `--device cuda` finds the GPU (the linker would otherwise drop it as unused).
fn link_libtorch() {
    println!("cargo::rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
        if std::path::Path::new(&dir).join("libtorch_cuda.so").exists() {
            println!("cargo::rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
        }
    }
}
