//! Fails when a committed `.spv` is not what its GLSL source compiles to today.

#[test]
fn committed_spirv_matches_sources() {
    let mut stale = Vec::new();
    for v in snf_spirv::VARIANTS {
        let fresh = snf_spirv::compile(v).unwrap_or_else(|e| panic!("{e}"));
        let committed = std::fs::read(snf_spirv::spv_path(v)).unwrap_or_default();
        if committed != fresh {
            stale.push(v.name);
        }
    }
    assert!(stale.is_empty(), "stale SPIR-V (run `cargo run -p snf-spirv` and commit): {stale:?}");
}

#[test]
fn every_source_is_compiled() {
    // A .comp that no variant lists would silently never reach the engine.
    for entry in std::fs::read_dir(snf_spirv::kernel_dir()).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if name.ends_with(".comp") {
            assert!(
                snf_spirv::VARIANTS.iter().any(|v| v.source == name),
                "{name} is not listed in snf_spirv::VARIANTS"
            );
        }
    }
}
