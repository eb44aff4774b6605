//! Layered TOML configs: a file may name another as its `base` and give only what it changes.
//!
//! ```toml
//! # configs/recovery-finetune.toml
//! base = "recovery.toml"     # relative to this file
//! [ppo]
//! desired_kl = 0.005         # everything else as recovery.toml
//! ```
//!
//! Tables merge key by key (recursively); any other value, arrays included, replaces the base's.
//! A base may have its own base; a loop or a chain deeper than [`MAX_BASE_DEPTH`] is refused.
//! Training writes the complete, merged config into its run folder, so a run never depends on the
//! chain it was started from.

use crate::TaskError;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// How many `base` links a chain may have (a guard; loops are caught by name). This project's own
/// fine-tune chains reach ten links (configs/recovery-settled-time97-big.toml).
pub const MAX_BASE_DEPTH: usize = 16;

/// Reads `path` into `T`, following `base` links. A file without `base` is parsed as it is, so its
/// errors keep their line and column.
pub fn load_layered<T: DeserializeOwned>(path: &Path) -> Result<T, TaskError> {
    let origin = path.display().to_string();
    let text = read(path)?;
    let table = parse(&text, &origin)?;
    if !table.contains_key("base") {
        let cfg = toml::from_str(&text).map_err(|e| TaskError::Config {
            origin: origin.clone(),
            msg: e.to_string(),
        })?;
        finite(&toml::Value::Table(table), &origin)?;
        return Ok(cfg);
    }
    let merged = toml::Value::Table(resolve(path, table, &mut vec![canonical(path)])?);
    let origin = format!("{origin} (merged with its base chain)");
    finite(&merged, &origin)?;
    merged
        .try_into()
        .map_err(|e: toml::de::Error| TaskError::Config {
            origin,
            msg: e.message().to_string(),
        })
}

/// Every number of a config finite ([`quadwheel_robot::config_check`]), or an error naming the
/// file, the field and the value.
fn finite(value: &toml::Value, origin: &str) -> Result<(), TaskError> {
    quadwheel_robot::config_check::check_finite(value).map_err(|msg| TaskError::Config {
        origin: origin.to_string(),
        msg,
    })
}

fn read(path: &Path) -> Result<String, TaskError> {
    std::fs::read_to_string(path).map_err(|source| TaskError::Io {
        path: path.display().to_string(),
        source,
    })
}

fn parse(text: &str, origin: &str) -> Result<toml::Table, TaskError> {
    text.parse::<toml::Table>().map_err(|e| TaskError::Config {
        origin: origin.to_string(),
        msg: e.to_string(),
    })
}

fn canonical(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
}

/// `table` (read from `path`) merged over its base chain; `seen` holds the files already on it.
fn resolve(
    path: &Path,
    mut table: toml::Table,
    seen: &mut Vec<PathBuf>,
) -> Result<toml::Table, TaskError> {
    let origin = path.display().to_string();
    let Some(base) = table.remove("base") else {
        return Ok(table);
    };
    let toml::Value::String(base) = base else {
        return Err(TaskError::Config {
            origin,
            msg: format!("base must be a file name (a string), got {base}"),
        });
    };
    let base_path = path.parent().unwrap_or(Path::new(".")).join(&base);
    let key = canonical(&base_path);
    if seen.contains(&key) {
        return Err(TaskError::Config {
            origin,
            msg: format!(
                "base = \"{base}\" makes a loop: {} is already on the chain",
                base_path.display()
            ),
        });
    }
    if seen.len() > MAX_BASE_DEPTH {
        return Err(TaskError::Config {
            origin,
            msg: format!("more than {MAX_BASE_DEPTH} base links"),
        });
    }
    seen.push(key);
    let base_text = read(&base_path).map_err(|e| TaskError::Config {
        origin: origin.clone(),
        msg: format!("its base: {e}"),
    })?;
    let base_table = parse(&base_text, &base_path.display().to_string())?;
    let mut merged = resolve(&base_path, base_table, seen)?;
    quadwheel_robot::fsutil::overlay(&mut merged, table);
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        a: i64,
        list: Vec<i64>,
        inner: Inner,
    }
    #[derive(serde::Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        x: f64,
        y: f64,
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("qw-layered-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn child_overrides_base_key_by_key() {
        let d = dir("merge");
        std::fs::write(
            d.join("base.toml"),
            "a = 1\nlist = [1, 2, 3]\n[inner]\nx = 1.0\ny = 2.0\n",
        )
        .unwrap();
        std::fs::write(
            d.join("mid.toml"),
            "base = \"base.toml\"\nlist = [9]\n[inner]\ny = 5.0\n",
        )
        .unwrap();
        std::fs::write(d.join("top.toml"), "base = \"mid.toml\"\na = 7\n").unwrap();
        let c: Cfg = load_layered(&d.join("top.toml")).unwrap();
        assert_eq!(
            c,
            Cfg {
                a: 7,
                list: vec![9],
                inner: Inner { x: 1.0, y: 5.0 }
            }
        );
    }

    #[test]
    fn locomotion_finetune_is_locomotion_with_a_sharper_kernel() {
        use crate::locomotion::LocomotionTrainConfig;
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let base = LocomotionTrainConfig::from_file(&dir.join("locomotion.toml")).unwrap();
        let ft = LocomotionTrainConfig::from_file(&dir.join("locomotion-finetune.toml")).unwrap();
        let mut want = base;
        want.task.rewards.tracking_sigma2 = 0.1;
        assert_eq!(ft, want);
    }

    #[test]
    fn loops_missing_bases_and_unknown_fields_are_named() {
        let d = dir("errors");
        std::fs::write(d.join("p.toml"), "base = \"q.toml\"\na = 1\n").unwrap();
        std::fs::write(d.join("q.toml"), "base = \"p.toml\"\n").unwrap();
        let e = load_layered::<Cfg>(&d.join("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("loop"), "{e}");

        std::fs::write(d.join("r.toml"), "base = \"nowhere.toml\"\n").unwrap();
        let e = load_layered::<Cfg>(&d.join("r.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nowhere.toml"), "{e}");

        std::fs::write(d.join("s.toml"), "base = 3\n").unwrap();
        let e = load_layered::<Cfg>(&d.join("s.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("base must be a file name"), "{e}");

        std::fs::write(
            d.join("b.toml"),
            "a = 1\nlist = []\n[inner]\nx = 1.0\ny = 2.0\n",
        )
        .unwrap();
        std::fs::write(d.join("t.toml"), "base = \"b.toml\"\n[inner]\nz = 1.0\n").unwrap();
        let e = load_layered::<Cfg>(&d.join("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.toml") && e.contains('z'), "{e}");
    }
}
