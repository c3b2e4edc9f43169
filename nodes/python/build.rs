//! The module loads libtorch (through the core) and libmujoco from the checkout's .deps/
//! (launch_scripts/setup.sh), wherever Python imports it from. It is installed into
//! .deps/venv/lib/pythonX.Y/site-packages/qvec_arms/ of the same checkout
//! (launch_scripts/setup_python.sh), so the rpath names .deps relative to the module first, and
//! then by its absolute path, for a module loaded from elsewhere.
fn main() {
    // Read when cargo runs the script, not compiled into it: a build script's binary is shared by
    // every checkout that builds into the same target folder.
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for a build script");
    let root = std::path::Path::new(&manifest).join("../..");
    let root = root.canonicalize().unwrap_or(root);
    let deps = root.join(".deps");
    let up = "$ORIGIN/../../../../..";
    println!(
        "cargo:rustc-link-arg-cdylib=-Wl,-rpath,{up}/py/torch/lib:{up}/mujoco:{}:{}",
        deps.join("py/torch/lib").display(),
        deps.join("mujoco").display()
    );
}
