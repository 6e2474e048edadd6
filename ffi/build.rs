//! Gives the shared library its SONAME, `libscatternerf.so.<major>` from the crate version, so
//! that programs linked against it record the ABI they need and an incompatible release can be
//! installed beside it (`ffi/install` lays out the .so.X.Y.Z / .so.X / .so chain).

fn main() {
    let major = std::env::var("CARGO_PKG_VERSION_MAJOR").unwrap_or_else(|_| "0".into());
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libscatternerf.so.{major}");
    }
    println!("cargo:rerun-if-changed=build.rs");
}
