//! Every config the repository ships loads: a fine-tune chain that grew past the base-link guard,
//! or a key renamed in the code, is caught here and not by the user who runs the committed command.

use quadwheel_tasks::locomotion::LocomotionTrainConfig;
use quadwheel_tasks::recovery::RecoveryTrainConfig;
use std::path::PathBuf;

fn configs_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

fn shipped(prefix: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(configs_dir())
        .expect("configs/")
        .map(|e| e.expect("configs/ entry").path())
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with(prefix) && name.ends_with(".toml")
        })
        .collect();
    files.sort();
    files
}

#[test]
fn every_shipped_recovery_config_loads() {
    let files = shipped("recovery");
    assert!(files.len() > 10, "{files:?}");
    for f in &files {
        if let Err(e) = RecoveryTrainConfig::from_file(f) {
            panic!("{}: {e}", f.display());
        }
    }
}

#[test]
fn every_shipped_locomotion_config_loads() {
    let files = shipped("locomotion");
    assert!(!files.is_empty());
    for f in &files {
        if let Err(e) = LocomotionTrainConfig::from_file(f) {
            panic!("{}: {e}", f.display());
        }
    }
}

#[test]
fn the_recovery_terrain_hashes_as_it_did_for_the_datasets_made_before_new_terrain_fields() {
    // `collect-poses` datasets name their terrain by this hash. Fields added to the terrain config
    // later (`border`, `slope_platform`, `slope_border`) must leave it alone while unset, or every
    // dataset made before them would be refused. The value: the header of the 100,000-pose dataset
    // (`collect-poses --count 100000`, configs/recovery.toml), made before the slope fields.
    let cfg = RecoveryTrainConfig::from_file(&configs_dir().join("recovery.toml")).unwrap();
    let terrain = quadwheel_sim::Terrain::generate(&cfg.terrain);
    assert_eq!(
        quadwheel_tasks::poses::terrain_hash(&terrain),
        6_099_430_306_562_887_579
    );
}
