//! Shared build script for every crate whose binaries or tests link MuJoCo: puts the folder that
//! `scripts/setup-mujoco.sh` fills (named by `MUJOCO_DYNAMIC_LINK_DIR`, set absolute by
//! `.cargo/config.toml`) on the rpath, so `cargo test` and `cargo run` find `libmujoco.so.3.17.0`
//! wherever the target directory lives.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
