//! The shard files of `eval nav`, `eval nav-suite`, `eval tracking`, `eval terrain` and `eval
//! localization` (`--shard I/N --json`): one JSON object with the [`ShardHeader`] fields and the
//! shard's per-trial records; and their merge back into one run's records, in the unsharded run's
//! order, for the command's own summary and report.

use anyhow::{Context, Result};
use quadwheel_tasks::shard::{check_one_run, Shard, ShardHeader};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `kind` of each command's shard files.
pub const NAV: &str = "eval nav";
pub const NAV_SUITE: &str = "eval nav-suite";
pub const TRACKING: &str = "eval tracking";
pub const TERRAIN: &str = "eval terrain";
pub const LOCALIZATION: &str = "eval localization";

/// What a sharded evaluation prints with `--json`. `settings.units` is the number of trials of
/// the whole run (the records' `unit` indices run over 0..units).
#[derive(Serialize, Deserialize)]
pub struct ShardFile<R> {
    pub kind: String,
    pub shard: Shard,
    pub settings: serde_json::Value,
    pub inputs: serde_json::Value,
    pub records: Vec<R>,
}

impl<R> ShardFile<R> {
    fn header(&self) -> ShardHeader {
        ShardHeader {
            kind: self.kind.clone(),
            shard: self.shard,
            settings: self.settings.clone(),
            inputs: self.inputs.clone(),
        }
    }
}

/// How a command splits its trials: round robin (unit u is shard u % N's) or in contiguous
/// blocks ([`Shard::block`]).
#[derive(Clone, Copy)]
pub enum Split {
    RoundRobin,
    Blocks,
}

impl Split {
    /// The index of the shard of `count` that runs unit `unit` of `total`.
    pub fn owner(self, unit: usize, count: usize, total: usize) -> usize {
        match self {
            Split::RoundRobin => unit % count,
            Split::Blocks => Shard::block_owner(unit, count, total),
        }
    }
}

/// Prints a shard's file (`--json`) or, without it, notes that its table is of its own trials.
pub fn print_shard<R: Serialize>(file: &ShardFile<R>, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(file)?);
    } else {
        eprintln!(
            "shard {}: the report of its {} trials only (--json prints its records for `quadwheel merge`)",
            file.shard,
            file.records.len()
        );
    }
    Ok(())
}

/// The `kind` of a JSON shard file (`None` when it has none).
pub fn kind_of(path: &Path) -> Result<Option<String>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    #[derive(Deserialize)]
    struct Kind {
        kind: Option<String>,
    }
    let k: Kind = serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is not a shard file (`--shard I/N --json` output)",
            path.display()
        )
    })?;
    Ok(k.kind)
}

/// Reads the shard files of one `kind` run and puts their records together in unit order,
/// checking that they are of one run (settings, input hashes), every shard once, that each
/// record is its shard's and that every unit of the run is there exactly once. `unit` gives a
/// record's index, `split` the command's split. Returns the settings of the run and its records.
pub fn merge<R: DeserializeOwned>(
    files: &[PathBuf],
    kind: &str,
    split: Split,
    unit: impl Fn(&R) -> usize,
) -> Result<(serde_json::Value, Vec<R>)> {
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    let mut parsed: Vec<ShardFile<R>> = Vec::with_capacity(files.len());
    for (f, name) in files.iter().zip(&names) {
        let other = kind_of(f)?;
        anyhow::ensure!(
            other.as_deref() == Some(kind),
            "{name} is a shard of `{}`, not of `{kind}`",
            other.as_deref().unwrap_or("(no kind)")
        );
        let text = std::fs::read_to_string(f).with_context(|| format!("reading {name}"))?;
        let file: ShardFile<R> = serde_json::from_str(&text)
            .with_context(|| format!("{name} is not an `{kind} --shard I/N --json` output"))?;
        parsed.push(file);
    }
    let headers: Vec<ShardHeader> = parsed.iter().map(ShardFile::header).collect();
    let named: Vec<(&str, &ShardHeader)> = names.iter().map(String::as_str).zip(&headers).collect();
    check_one_run(&named)?;
    let settings = headers[0].settings.clone();
    let total = settings["units"].as_u64().with_context(|| {
        format!(
            "{}: settings.units (the run's trial count) is missing",
            names[0]
        )
    })? as usize;
    let count = headers[0].shard.count;
    let mut slots: Vec<Option<(usize, R)>> = (0..total).map(|_| None).collect();
    for (k, file) in parsed.into_iter().enumerate() {
        let (name, shard) = (&names[k], file.shard);
        for r in file.records {
            let u = unit(&r);
            anyhow::ensure!(
                u < total && split.owner(u, count, total) == shard.index,
                "{name} (shard {shard}) holds trial {u}, which is not its own (the run has {total})"
            );
            anyhow::ensure!(
                slots[u].is_none(),
                "{name} (shard {shard}) holds trial {u} twice"
            );
            slots[u] = Some((k, r));
        }
    }
    let mut out = Vec::with_capacity(total);
    for (u, slot) in slots.into_iter().enumerate() {
        match slot {
            Some((_, r)) => out.push(r),
            None => {
                let owner = split.owner(u, count, total);
                let at = headers
                    .iter()
                    .position(|h| h.shard.index == owner)
                    .map_or_else(String::new, |i| names[i].clone());
                anyhow::bail!("trial {u} is missing from {at} (shard {owner}/{count})");
            }
        }
    }
    Ok((settings, out))
}

/// FNV-1a hashes of the files that exist among `paths` (named by `key`), `null` for the others.
pub fn hashes(paths: &[(&str, Option<&Path>)]) -> Result<serde_json::Value> {
    let mut m = serde_json::Map::new();
    for (key, p) in paths {
        let v = match p {
            Some(p) if p.exists() => serde_json::Value::String(
                quadwheel_tasks::shard::file_hash(p)
                    .with_context(|| format!("hashing {}", p.display()))?,
            ),
            _ => serde_json::Value::Null,
        };
        m.insert(format!("{key}_fnv1a"), v);
    }
    Ok(serde_json::Value::Object(m))
}

/// `settings[key]` as a string (named in the error when absent).
pub fn setting_str<'a>(settings: &'a serde_json::Value, key: &str) -> Result<&'a str> {
    settings[key]
        .as_str()
        .with_context(|| format!("the shards' settings have no `{key}`"))
}

/// `settings[key]` as a number (named in the error when absent).
pub fn setting_u64(settings: &serde_json::Value, key: &str) -> Result<u64> {
    settings[key]
        .as_u64()
        .with_context(|| format!("the shards' settings have no `{key}`"))
}
