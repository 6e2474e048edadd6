//! Files from users and files for users: only regular files are read (a FIFO would block
//! forever, `/dev/zero` would fill memory), every read has a size cap, every output replaces
//! its predecessor atomically (write a temporary file in the same folder, fsync, rename), and
//! names that become file names are reduced to a safe alphabet.

use crate::error::{Error, Result};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// The largest `transforms.json` (or other JSON input) read: 64 MiB.
pub const MAX_JSON_BYTES: u64 = 64 << 20;

/// The longest name used as a file stem.
pub const MAX_STEM_CHARS: usize = 128;

fn data_error(path: &Path, field: &str, msg: impl Into<String>) -> Error {
    Error::Data { file: path.display().to_string(), field: field.into(), msg: msg.into() }
}

/// Why `path` cannot be read as a regular file, if it cannot: missing, a directory, or a
/// FIFO, device or socket. Symbolic links are followed.
pub fn regular_file_problem(path: &Path) -> Option<String> {
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some("not found".into()),
        Err(e) => Some(format!("cannot be read: {e}")),
        Ok(m) if m.is_dir() => Some("is a directory, not a file".into()),
        Ok(m) if !m.is_file() => Some("is not a regular file (a FIFO, device or socket)".into()),
        Ok(_) => None,
    }
}

/// Reads a regular file of at most `max_bytes` bytes. `field` names it in errors.
pub fn read_regular(path: &Path, max_bytes: u64, field: &str) -> Result<Vec<u8>> {
    if let Some(p) = regular_file_problem(path) {
        return Err(data_error(path, field, p));
    }
    let file = std::fs::File::open(path).map_err(|e| data_error(path, field, format!("cannot open: {e}")))?;
    let mut bytes = Vec::new();
    // One byte more than allowed tells an over-long file (or one that grows while read) apart.
    file.take(max_bytes + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| data_error(path, field, format!("cannot read: {e}")))?;
    if bytes.len() as u64 > max_bytes {
        return Err(data_error(path, field, format!("larger than the {max_bytes} bytes allowed")));
    }
    Ok(bytes)
}

/// The temporary sibling that [`write_atomic`] writes first.
fn temporary_sibling(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Replaces `path` with `bytes` atomically: a reader (or a crash) sees the old file or the new
/// one, never a partial one. Writes a temporary file in the same folder, fsyncs it, renames it
/// over `path` and fsyncs the folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |e: std::io::Error| data_error(path, "(output)", e.to_string());
    let tmp = temporary_sibling(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    sync_dir(path.parent().unwrap_or(Path::new(".")));
    Ok(())
}

/// Flushes a folder's entries (renames) to disk; best effort, as not every filesystem can.
pub fn sync_dir(dir: &Path) {
    let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// `name` as a file stem that stays inside its folder: characters outside `[A-Za-z0-9._-]`
/// become `_`, a leading `.` becomes `_` (no hidden files, no `..`), at most
/// [`MAX_STEM_CHARS`] characters, and an empty name becomes `frame`.
pub fn safe_stem(name: &str) -> String {
    let mut s: String = name
        .chars()
        .take(MAX_STEM_CHARS)
        .map(|c| if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') { c } else { '_' })
        .collect();
    if s.starts_with('.') {
        s.replace_range(..1, "_");
    }
    if s.is_empty() {
        s.push_str("frame");
    }
    s
}

/// The entries a fit writes at the top of its output folder, in the order they are moved in
/// (`scene.snf` last: a folder whose scene.snf is new has every other output of that fit).
pub const FIT_OUTPUTS: [&str; 5] = ["frames", "contact_sheet.png", "fog_estimate.json", "report.json", "scene.snf"];

const STAGING_PREFIX: &str = ".snf-staging-";

/// An output folder being written: everything goes to a staging folder inside it first and
/// is moved in by [`OutputFolder::commit`], so that a fit that fails, is killed or is
/// interrupted leaves the previous outputs as they were, and a finished one replaces them
/// whole (each move is an atomic rename; the folder `frames` is swapped in two renames).
#[derive(Debug)]
pub struct OutputFolder {
    out: PathBuf,
    staging: PathBuf,
}

impl OutputFolder {
    /// Checks `out` before any work is done: not empty, a folder (created if missing) that
    /// can be written, and holding none of `inputs` where an output would be written (a fit
    /// into its own scene folder must not overwrite a frame). Creates the staging folder and
    /// removes those that killed runs left behind.
    pub fn prepare(out: &Path, inputs: &[PathBuf]) -> Result<OutputFolder> {
        let bad = |msg: String| data_error(out, "(output folder)", msg);
        if out.as_os_str().is_empty() {
            return Err(bad("the output folder is an empty path".into()));
        }
        if out.exists() && !out.is_dir() {
            return Err(bad("exists and is not a folder".into()));
        }
        std::fs::create_dir_all(out).map_err(|e| bad(format!("cannot create: {e}")))?;
        let canonical = out.canonicalize().map_err(|e| bad(format!("cannot resolve: {e}")))?;
        for input in inputs {
            let Ok(p) = input.canonicalize() else { continue };
            if let Some(hit) = FIT_OUTPUTS.iter().find(|name| p.starts_with(canonical.join(name))) {
                return Err(bad(format!(
                    "holds the input {} where the output {hit} is written; choose another --out",
                    input.display()
                )));
            }
        }
        if let Ok(entries) = std::fs::read_dir(out) {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(STAGING_PREFIX) {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let staging = out.join(format!("{STAGING_PREFIX}{}", std::process::id()));
        std::fs::create_dir_all(&staging).map_err(|e| bad(format!("cannot be written: {e}")))?;
        // A folder that lets us create entries may still refuse data (a full or quota'd disk).
        let probe = staging.join("probe");
        std::fs::write(&probe, b"probe").and_then(|_| std::fs::remove_file(&probe)).map_err(|e| {
            let _ = std::fs::remove_dir_all(&staging);
            bad(format!("cannot be written: {e}"))
        })?;
        Ok(OutputFolder { out: out.to_path_buf(), staging })
    }

    /// Where the outputs are written until [`OutputFolder::commit`].
    pub fn staging(&self) -> &Path {
        &self.staging
    }

    /// Moves every staged output into the folder, replacing the previous ones, in
    /// [`FIT_OUTPUTS`] order, and removes the staging folder.
    pub fn commit(self) -> Result<()> {
        let io = |p: &Path, e: std::io::Error| data_error(p, "(output)", e.to_string());
        for name in FIT_OUTPUTS {
            let (from, to) = (self.staging.join(name), self.out.join(name));
            if !from.exists() {
                continue;
            }
            if from.is_dir() && to.exists() {
                let old = self.staging.join(format!("{name}.previous"));
                std::fs::rename(&to, &old).map_err(|e| io(&to, e))?;
            }
            std::fs::rename(&from, &to).map_err(|e| io(&to, e))?;
        }
        sync_dir(&self.out);
        std::fs::remove_dir_all(&self.staging).map_err(|e| io(&self.staging, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stems_cannot_leave_their_folder() {
        for bad in ["../x", "/abs/x", "..", ".", "a/../../b", "C:\\x", "", "x\0y", "\u{202e}gnp.exe"] {
            let s = safe_stem(bad);
            assert!(!s.contains('/') && !s.contains('\\') && !s.starts_with('.') && !s.is_empty(), "{bad:?} -> {s:?}");
            assert!(s.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)), "{bad:?} -> {s:?}");
        }
        assert_eq!(safe_stem("frame_0001"), "frame_0001");
        assert_eq!(safe_stem(&"a".repeat(1000)).len(), MAX_STEM_CHARS);
    }

    #[test]
    fn reads_only_regular_files_within_the_cap() {
        let dir = std::env::temp_dir().join(format!("snf_files_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("a.json");
        std::fs::write(&f, b"0123456789").unwrap();
        assert_eq!(read_regular(&f, 10, "x").unwrap().len(), 10);
        assert!(read_regular(&f, 9, "x").unwrap_err().to_string().contains("larger than"));
        assert!(read_regular(&dir, 10, "x").unwrap_err().to_string().contains("directory"));
        assert!(read_regular(&dir.join("none"), 10, "x").unwrap_err().to_string().contains("not found"));
        let e = read_regular(Path::new("/dev/zero"), 10, "x").unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_output_folder_is_checked_first_and_replaced_whole() {
        let dir = std::env::temp_dir().join(format!("snf_outfolder_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("frames")).unwrap();
        let input = dir.join("frames").join("f0.png");
        std::fs::write(&input, b"input").unwrap();
        let e = OutputFolder::prepare(&dir, std::slice::from_ref(&input)).unwrap_err().to_string();
        assert!(e.contains("holds the input") && e.contains("frames"), "{e}");
        assert!(OutputFolder::prepare(Path::new(""), &[]).unwrap_err().to_string().contains("empty path"));
        let e = OutputFolder::prepare(&input, &[]).unwrap_err().to_string();
        assert!(e.contains("not a folder"), "{e}");
        let e = OutputFolder::prepare(Path::new("/dev/null"), &[]).unwrap_err().to_string();
        assert!(e.contains("not a folder"), "{e}");
        // Inputs beside the outputs (a scene's images/ folder) are fine.
        let out = dir.join("out");
        let first = OutputFolder::prepare(&out, &[dir.join("images/a.png")]).unwrap();
        std::fs::create_dir_all(first.staging().join("frames")).unwrap();
        std::fs::write(first.staging().join("frames/a.png"), b"1").unwrap();
        std::fs::write(first.staging().join("report.json"), b"1").unwrap();
        first.commit().unwrap();
        // A second run that dies before committing changes nothing; the next one cleans up.
        let dead = OutputFolder::prepare(&out, &[]).unwrap();
        std::fs::write(dead.staging().join("report.json"), b"2").unwrap();
        std::mem::forget(dead);
        let second = OutputFolder::prepare(&out, &[]).unwrap();
        assert_eq!(std::fs::read(out.join("report.json")).unwrap(), b"1");
        std::fs::create_dir_all(second.staging().join("frames")).unwrap();
        std::fs::write(second.staging().join("frames/b.png"), b"2").unwrap();
        std::fs::write(second.staging().join("report.json"), b"2").unwrap();
        second.commit().unwrap();
        assert_eq!(std::fs::read(out.join("report.json")).unwrap(), b"2");
        assert!(!out.join("frames/a.png").exists() && out.join("frames/b.png").exists(), "frames of one fit only");
        let names: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 2, "no staging folder left: {names:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn atomic_writes_replace_and_leave_no_temporary() {
        let dir = std::env::temp_dir().join(format!("snf_atomic_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("scene.snf");
        write_atomic(&f, b"old").unwrap();
        write_atomic(&f, b"new").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no temporary left behind");
        assert!(write_atomic(&dir.join("missing").join("x"), b"x").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
