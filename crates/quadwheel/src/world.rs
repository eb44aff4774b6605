//! `quadwheel world generate`: procedural navigation worlds (quadwheel_robot::worldgen) as TOML
//! world files.

use anyhow::{bail, Context, Result};
use quadwheel_robot::worldgen::{generate, GenConfig, GeneratedWorld, WorldKind};
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum WorldWhat {
    /// Write a generated world file (or, with --count, a folder of them), checked solvable for the
    /// robot's footprint.
    Generate(GenerateArgs),
}

#[derive(clap::Args)]
pub struct GenerateArgs {
    /// office | corridor | warehouse | clutter | mixed (one of the four, picked from the seed).
    #[arg(long)]
    pub kind: WorldKind,
    /// The same kind and seed give the same world.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The world file to write; with --count, the folder to write `<kind>-s<seed>.toml` files in.
    #[arg(long)]
    pub out: PathBuf,
    /// Write this many worlds, of seeds seed, seed + 1, ..., into the folder --out.
    #[arg(long, value_parser = crate::positive::<u64>)]
    pub count: Option<u64>,
    /// Generator settings: a TOML file of quadwheel_robot::worldgen::GenConfig's fields (footprint
    /// radius, route length range, ...); unnamed fields keep their defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

pub fn run(what: WorldWhat) -> Result<()> {
    match what {
        WorldWhat::Generate(a) => generate_cmd(&a),
    }
}

fn generate_cmd(a: &GenerateArgs) -> Result<()> {
    let cfg = match &a.config {
        None => GenConfig::default(),
        Some(p) => load_config(p)?,
    };
    match a.count {
        None => {
            let g = generate(a.kind, a.seed, &cfg)?;
            write_world(&a.out, &g)
        }
        Some(0) => bail!("--count 0 writes nothing: give at least 1"),
        Some(count) => {
            if a.out.is_file() {
                bail!(
                    "--out {} is a file; with --count it names a folder",
                    a.out.display()
                );
            }
            std::fs::create_dir_all(&a.out)
                .with_context(|| format!("creating folder {}", a.out.display()))?;
            for i in 0..count {
                let seed = a.seed.checked_add(i).with_context(|| {
                    format!("--seed {} + --count {count} overflows a u64", a.seed)
                })?;
                let g = generate(a.kind, seed, &cfg)?;
                write_world(&a.out.join(format!("{}-s{seed}.toml", a.kind)), &g)?;
            }
            Ok(())
        }
    }
}

fn load_config(path: &Path) -> Result<GenConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading generator config {}", path.display()))?;
    let cfg: GenConfig =
        toml::from_str(&text).with_context(|| format!("generator config {}", path.display()))?;
    cfg.validate()
        .with_context(|| format!("generator config {}", path.display()))?;
    Ok(cfg)
}

/// Writes the world atomically ([`quadwheel_robot::fsutil::write_atomic`]); one line on stderr
/// says what it is.
fn write_world(path: &Path, g: &GeneratedWorld) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating folder {}", dir.display()))?;
    }
    quadwheel_robot::fsutil::write_atomic(path, g.to_toml_string().as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    let asked = if g.requested == g.kind {
        String::new()
    } else {
        format!(" (from {})", g.requested)
    };
    eprintln!(
        "{}: {}{asked} world, seed {}, route {:.2} m, {} boxes, friction {}",
        path.display(),
        g.kind,
        g.seed,
        g.route_m,
        g.world.boxes.len(),
        g.world.ground.friction
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(subcommand)]
        what: WorldWhat,
    }

    fn parse(args: &[&str]) -> Result<WorldWhat, clap::Error> {
        Cli::try_parse_from(std::iter::once("world").chain(args.iter().copied())).map(|c| c.what)
    }

    #[test]
    fn writes_one_world_and_a_folder_of_them() {
        let dir = std::env::temp_dir().join(format!("qw-worldgen-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let file = dir.join("office.toml");
        let file_arg = file.to_string_lossy().into_owned();
        run(parse(&[
            "generate", "--kind", "office", "--seed", "3", "--out", &file_arg,
        ])
        .unwrap())
        .unwrap();
        let w = quadwheel_robot::World::from_file(&file).unwrap();
        assert_eq!(w.name, "office-s3");
        assert!(!dir.join("office.toml.tmp").exists());
        let many = dir.join("many");
        let many_arg = many.to_string_lossy().into_owned();
        run(parse(&[
            "generate", "--kind", "clutter", "--seed", "5", "--count", "2", "--out", &many_arg,
        ])
        .unwrap())
        .unwrap();
        for s in [5, 6] {
            let w = quadwheel_robot::World::from_file(&many.join(format!("clutter-s{s}.toml")))
                .unwrap();
            assert_eq!(w.name, format!("clutter-s{s}"));
        }
        let e = run(parse(&[
            "generate", "--kind", "clutter", "--count", "2", "--out", &file_arg,
        ])
        .unwrap())
        .unwrap_err()
        .to_string();
        assert!(e.contains("is a file"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_bad_kind_or_config_is_named() {
        let e = parse(&["generate", "--kind", "forest", "--out", "x.toml"])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("forest"), "{e}");
        let dir = std::env::temp_dir().join(format!("qw-worldgen-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = dir.join("gen.toml");
        std::fs::write(&cfg, "footprint_radius_m = -1.0\n").unwrap();
        let e = load_config(&cfg).unwrap_err();
        let e = format!("{e:#}");
        assert!(
            e.contains("gen.toml") && e.contains("footprint_radius_m"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
