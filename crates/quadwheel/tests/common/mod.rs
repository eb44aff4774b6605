//! What the CLI's end-to-end tests share: the workspace root, a fresh temporary folder, and
//! running the release binary.
#![allow(dead_code)] // each test crate uses its own subset

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// An empty folder `qw-<test crate>-<name>-<pid>` under the system's temporary folder.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "qw-{}-{name}-{}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `quadwheel ARGS` in the workspace: (success, stdout, stderr).
pub fn quadwheel(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_quadwheel"))
        .current_dir(workspace_root())
        .args(args)
        .output()
        .expect("the binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The stdout of `quadwheel ARGS`, which must succeed.
pub fn ok(args: &[&str]) -> String {
    let (success, stdout, stderr) = quadwheel(args);
    assert!(success, "quadwheel {args:?} failed: {stderr}");
    stdout
}

/// The error `quadwheel ARGS` fails with.
pub fn refused(args: &[&str]) -> String {
    let (success, stdout, stderr) = quadwheel(args);
    assert!(!success, "quadwheel {args:?} succeeded: {stdout}");
    stderr
}

pub fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}
