//! Sharded runs (`--shard I/N`) and their merge (`quadwheel merge`): the pieces every sharded
//! command shares. A shard of N runs exactly the work an unsharded run gives it (per-trial seeds come
//! from the run seed and the trial index, never from the shard) and records the run's settings and
//! input hashes; the merge checks its files form one run (same settings and hashes, one shard count,
//! every index once) before it puts their records together.

use crate::TaskError;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// Shard `index` of `count` (`--shard I/N`, 0 <= I < N).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("`{s}` is not a shard I/N (0 <= I < N, e.g. 0/8)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// The whole run as one shard.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether work unit `unit` (a chunk of trials, a block of drops) is this shard's: units go
    /// round robin, so every shard gets a share of each terrain and of the run's start and end.
    pub fn owns(&self, unit: usize) -> bool {
        unit % self.count == self.index
    }

    /// This shard's contiguous block of `total` units: `[I * total / N, (I + 1) * total / N)`
    /// (for the evaluations whose trials run in one loop, or whose worlds cost a survey each).
    pub fn block(&self, total: usize) -> std::ops::Range<usize> {
        let at = |i: usize| (i as u128 * total as u128 / self.count as u128) as usize;
        at(self.index)..at(self.index + 1)
    }

    /// The index of the shard of `count` whose [`Shard::block`] of `total` holds `unit`.
    pub fn block_owner(unit: usize, count: usize, total: usize) -> usize {
        (0..count)
            .find(|&i| Shard { index: i, count }.block(total).contains(&unit))
            .unwrap_or(count)
    }
}

/// FNV-1a 64 of `bytes` as 16 hex digits (the inputs' hashes in a shard's record).
pub fn fnv1a_hex(bytes: &[u8]) -> String {
    format!("{:016x}", crate::poses::fnv1a(bytes))
}

/// [`fnv1a_hex`] of a file's bytes.
pub fn file_hash(path: &std::path::Path) -> Result<String, TaskError> {
    std::fs::read(path)
        .map(|b| fnv1a_hex(&b))
        .map_err(|source| TaskError::Io {
            path: path.display().to_string(),
            source,
        })
}

/// What every shard file says about its run: the command, which shard it is, the run's settings
/// (everything that changes its numbers) and hashes of its input files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardHeader {
    /// The command that made it (`eval recovery`, `collect-poses`).
    pub kind: String,
    pub shard: Shard,
    pub settings: Value,
    pub inputs: Value,
}

fn merge_err(msg: String) -> TaskError {
    TaskError::Merge(msg)
}

/// Checks that `files` (a name for the messages, and the header) are the shards of one run: one
/// command, the same settings and input hashes, one shard count and each index 0..N exactly once.
/// Returns the files' positions in shard order.
pub fn check_one_run(files: &[(&str, &ShardHeader)]) -> Result<Vec<usize>, TaskError> {
    let Some(&(first, h0)) = files.first() else {
        return Err(merge_err("no shard files given".into()));
    };
    for &(name, h) in &files[1..] {
        if h.kind != h0.kind {
            return Err(merge_err(format!(
                "{name} is a shard of `{}`, {first} of `{}`",
                h.kind, h0.kind
            )));
        }
        for (part, a, b) in [
            ("settings", &h0.settings, &h.settings),
            ("inputs", &h0.inputs, &h.inputs),
        ] {
            if let Some((key, va, vb)) = first_difference(a, b, part) {
                return Err(merge_err(format!(
                    "{name} is not of the same run as {first}: {key} is {vb} there, {va} in {first}"
                )));
            }
        }
        if h.shard.count != h0.shard.count {
            return Err(merge_err(format!(
                "{name} is shard {} of a {}-shard run, {first} of a {}-shard run",
                h.shard, h.shard.count, h0.shard.count
            )));
        }
    }
    let n = h0.shard.count;
    let mut at: Vec<Option<usize>> = vec![None; n];
    for (k, &(name, h)) in files.iter().enumerate() {
        if h.shard.index >= n {
            return Err(merge_err(format!(
                "{name}: shard {} is out of range",
                h.shard
            )));
        }
        if let Some(j) = at[h.shard.index] {
            return Err(merge_err(format!(
                "shard {} is given twice: {} and {name}",
                h.shard, files[j].0
            )));
        }
        at[h.shard.index] = Some(k);
    }
    let missing: Vec<String> = (0..n)
        .filter(|&i| at[i].is_none())
        .map(|i| format!("{i}/{n}"))
        .collect();
    if !missing.is_empty() {
        return Err(merge_err(format!(
            "shard{} {} of the run of {first} {} missing ({} of {n} given)",
            if missing.len() == 1 { "" } else { "s" },
            missing.join(", "),
            if missing.len() == 1 { "is" } else { "are" },
            files.len()
        )));
    }
    Ok(at.into_iter().flatten().collect())
}

/// The first place where `a` and `b` differ: its key path (`settings.seed`) and the two values as
/// short text (a multi-line string shows its first differing line).
pub fn first_difference(a: &Value, b: &Value, path: &str) -> Option<(String, String, String)> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let (va, vb) = (
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                );
                first_difference(va, vb, &format!("{path}.{k}"))
            })
        }
        (Value::String(x), Value::String(y))
            if x != y && (x.contains('\n') || y.contains('\n')) =>
        {
            let (mut lx, mut ly) = (x.lines(), y.lines());
            let mut line = 1;
            loop {
                match (lx.next(), ly.next()) {
                    (Some(p), Some(q)) if p == q => line += 1,
                    (p, q) => {
                        let show = |l: Option<&str>| format!("`{}`", l.unwrap_or("(end)"));
                        return Some((format!("{path} line {line}"), show(p), show(q)));
                    }
                }
            }
        }
        _ if a != b => {
            let show = |v: &Value| {
                let s = v.to_string();
                if s.chars().count() > 80 {
                    format!("{}...", s.chars().take(77).collect::<String>())
                } else {
                    s
                }
            };
            Some((path.to_string(), show(a), show(b)))
        }
        _ => None,
    }
}

/// `f64` as JSON with NaN as `null` and the infinities as `"inf"` / `"-inf"`, read back as they
/// were: a trial's time to success is NaN when it failed. serde_json's `float_roundtrip` (on in this
/// workspace) reads every finite value back to the same bits.
pub mod nan_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else if v.is_nan() {
            s.serialize_none()
        } else if *v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Num {
        F(f64),
        S(String),
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        match Option::<Num>::deserialize(d)? {
            None => Ok(f64::NAN),
            Some(Num::F(v)) => Ok(v),
            Some(Num::S(s)) => match s.as_str() {
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                _ => Err(serde::de::Error::custom(format!(
                    "`{s}` is not a number, null, \"inf\" or \"-inf\""
                ))),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn header(index: usize, count: usize, seed: u64) -> ShardHeader {
        ShardHeader {
            kind: "eval recovery".into(),
            shard: Shard { index, count },
            settings: json!({"seed": seed, "config_toml": "a = 1\nb = 2\n"}),
            inputs: json!({"policy": "00ff"}),
        }
    }

    #[test]
    fn shard_specs_parse_and_bad_ones_are_named() {
        assert_eq!("2/8".parse::<Shard>(), Ok(Shard { index: 2, count: 8 }));
        for bad in ["8/8", "1", "a/2", "0/0", "-1/3"] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
        let s = Shard { index: 1, count: 3 };
        let owned: Vec<usize> = (0..8).filter(|&u| s.owns(u)).collect();
        assert_eq!(owned, [1, 4, 7]);
        let blocks: Vec<_> = (0..3)
            .map(|i| Shard { index: i, count: 3 }.block(8))
            .collect();
        assert_eq!(blocks, [0..2, 2..5, 5..8]);
        for u in 0..8 {
            assert!(blocks[Shard::block_owner(u, 3, 8)].contains(&u));
        }
        assert_eq!(Shard { index: 1, count: 4 }.block(2), 0..1);
    }

    #[test]
    fn one_run_is_accepted_in_any_order_and_mixed_missing_doubled_are_refused() {
        let (a, b, c) = (header(0, 3, 0), header(1, 3, 0), header(2, 3, 0));
        let order = check_one_run(&[("c.json", &c), ("a.json", &a), ("b.json", &b)]).unwrap();
        assert_eq!(order, [1, 2, 0]);
        let other = header(1, 3, 7);
        let e = check_one_run(&[("a.json", &a), ("x.json", &other), ("c.json", &c)])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.json") && e.contains("settings.seed") && e.contains('7'),
            "{e}"
        );
        let e = check_one_run(&[("a.json", &a), ("c.json", &c)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("1/3") && e.contains("missing"), "{e}");
        let e = check_one_run(&[
            ("a.json", &a),
            ("b.json", &b),
            ("b2.json", &b),
            ("c.json", &c),
        ])
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("twice") && e.contains("b.json") && e.contains("b2.json"),
            "{e}"
        );
        let mut four = header(1, 4, 0);
        let e = check_one_run(&[("a.json", &a), ("f.json", &four)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.json") && e.contains("4-shard"), "{e}");
        four.settings = json!({"seed": 0, "config_toml": "a = 1\nb = 3\n"});
        let e = check_one_run(&[("a.json", &a), ("f.json", &four)])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("settings.config_toml line 2") && e.contains("`b = 3`"),
            "{e}"
        );
    }

    #[test]
    fn nan_is_null_and_floats_come_back_to_the_same_bits() {
        #[derive(Serialize, Deserialize)]
        struct T(#[serde(with = "nan_null")] f64);
        let vals = [
            f64::NAN,
            0.1 + 0.2,
            1.0 / 3.0,
            2.2250738585072014e-308,
            123456.789e-7,
        ];
        for v in vals {
            let s = serde_json::to_string(&T(v)).unwrap();
            let back: T = serde_json::from_str(&s).unwrap();
            assert!(
                back.0.to_bits() == v.to_bits() || (v.is_nan() && back.0.is_nan()),
                "{s}"
            );
        }
        // A spread of values with many digits (the case a best-effort float parser gets wrong).
        let mut x = 0.123_456_789_f64;
        for _ in 0..10_000 {
            x = (x * 3.987_654_321 + 0.1).fract() * 17.0;
            let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
            assert_eq!(back.to_bits(), x.to_bits());
        }
    }
}
