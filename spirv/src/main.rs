//! Regenerates every committed `.spv` in `spirv/kernels/`: `cargo run -p snf-spirv`.

fn main() {
    let mut failed = false;
    for v in snf_spirv::VARIANTS {
        match snf_spirv::compile(v) {
            Ok(bytes) => {
                let path = snf_spirv::spv_path(v);
                let old = std::fs::read(&path).ok();
                if old.as_deref() != Some(bytes.as_slice()) {
                    if let Err(e) = std::fs::write(&path, &bytes) {
                        eprintln!("error: {}: {e}", path.display());
                        failed = true;
                        continue;
                    }
                    println!("wrote {} ({} bytes)", path.display(), bytes.len());
                } else {
                    println!("up to date {}", path.display());
                }
            }
            Err(e) => {
                eprintln!("error: {e}");
                failed = true;
            }
        }
    }
    if failed {
        std::process::exit(1);
    }
}
