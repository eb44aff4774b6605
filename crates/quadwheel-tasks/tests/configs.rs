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
