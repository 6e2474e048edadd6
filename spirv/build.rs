//! Debian's `libshaderc_combined.a` does not bundle glslang and SPIRV-Tools, so shaderc-sys'
//! static link leaves their symbols undefined; name the static libraries here. Their folder is
//! `SHADERC_LIB_DIR` when set, else the target's multiarch library folder
//! (`/usr/lib/<arch>-linux-gnu`, as shaderc-sys itself looks), so an aarch64 build host works
//! as an x86_64 one does.

use std::path::Path;

fn library_dir() -> String {
    if let Ok(dir) = std::env::var("SHADERC_LIB_DIR") {
        return dir;
    }
    let arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let arch = if arch == "x86" { "i386".to_string() } else { arch };
    let multiarch = format!("/usr/lib/{arch}-linux-gnu");
    if Path::new(&multiarch).exists() {
        multiarch
    } else if arch == "x86_64" && Path::new("/usr/lib64").exists() {
        "/usr/lib64".into()
    } else {
        "/usr/lib".into()
    }
}

fn main() {
    println!("cargo:rustc-link-search=native={}", library_dir());
    for lib in [
        "glslang",
        "MachineIndependent",
        "GenericCodeGen",
        "OSDependent",
        "OGLCompiler",
        "SPIRV",
        "SPIRV-Tools-opt",
        "SPIRV-Tools",
        "glslang-default-resource-limits",
    ] {
        println!("cargo:rustc-link-lib=static={lib}");
    }
    println!("cargo:rerun-if-env-changed=SHADERC_LIB_DIR");
}
