//! The module loads libtorch (through the core) and libmujoco from the workspace's .deps/
//! (launch_scripts/setup.sh), wherever Python imports it from: an absolute rpath, since the
//! package is installed into .deps/venv of this same checkout (launch_scripts/setup_python.sh).
fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let root = root.canonicalize().expect("the workspace root");
    let deps = root.join(".deps");
    println!("cargo:rustc-link-arg-cdylib=-Wl,-rpath,{}:{}", deps.join("py/torch/lib").display(), deps.join("mujoco").display());
}
