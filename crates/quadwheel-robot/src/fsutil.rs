//! The project's one atomic file write and its one TOML overlay.
//!
//! Every file the project writes for a reader to pick up (policies, checkpoints, maps, pose files,
//! configs, reports) goes through [`write_atomic`], so a reader sees the old file or the new one,
//! never a part. Every layering of one TOML config over another (`base =` chains, override files)
//! goes through [`overlay`].

use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically: a temp file in the same folder (`.{name}.tmp{pid}`), fsync,
/// then a rename onto `path`. On an error the temp file is removed. The folder must exist (callers
/// that make it do so first, e.g. with [`create_parent_dir`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temp_path(path);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Creates the folder `path` is in, and its parents, where missing (nothing for a bare file name).
pub fn create_parent_dir(path: &Path) -> std::io::Result<()> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir),
        _ => Ok(()),
    }
}

/// The temp file [`write_atomic`] writes before the rename: hidden, beside `path`, named per process.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.tmp{}", std::process::id()))
}

/// Lays `over` on `base`: tables merge key by key (recursively); any other value, arrays
/// included, replaces the base's.
pub fn overlay(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => overlay(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_and_leaves_no_temp_file() {
        let dir = std::env::temp_dir().join(format!("qw-fsutil-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec!["a.bin".to_string()]);
        assert!(write_atomic(&dir.join("missing/b.bin"), b"x").is_err());
        create_parent_dir(&dir.join("made/b.bin")).unwrap();
        write_atomic(&dir.join("made/b.bin"), b"x").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn overlay_merges_tables_and_replaces_the_rest() {
        let mut base: toml::Table = "a = 1\nl = [1, 2]\n[t]\nx = 1\ny = 2\n".parse().unwrap();
        let over: toml::Table = "l = [3]\nb = 2\n[t]\ny = 5\n".parse().unwrap();
        overlay(&mut base, over);
        let want: toml::Table = "a = 1\nb = 2\nl = [3]\n[t]\nx = 1\ny = 5\n"
            .parse()
            .unwrap();
        assert_eq!(base, want);
    }
}
