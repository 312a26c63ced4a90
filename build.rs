//! Sets the rpath to libtorch so binaries and tests run without LD_LIBRARY_PATH.

use std::path::Path;

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-changed=build.rs");
    let Ok(libtorch) = std::env::var("LIBTORCH") else {
        println!("cargo:warning=LIBTORCH is not set: run `make setup` first");
        return;
    };
    let lib = Path::new(&libtorch).join("lib");
    if !lib.exists() {
        println!(
            "cargo:warning=libtorch not found at {}: run `make setup` first",
            lib.display()
        );
        return;
    }
    // The real path inside the per-user cache, so the rpath survives the symlink changing.
    let lib = lib.canonicalize().unwrap_or(lib);
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
}
