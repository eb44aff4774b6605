//! What the DDS tests need from the environment, and a domain id of their own.
//!
//! RustDDS 0.15 discovers participants on the same host by unicast SPDP to
//! `127.0.0.1:<well-known port>` as well as by multicast (239.255.0.1), so in-process and
//! same-host tests need only a working loopback (`lo` up), not multicast. (rclpy's Fast DDS wants
//! multicast on `lo` to find RustDDS: see `scripts/ros2/test-rclpy.sh`.)

use std::net::UdpSocket;
use std::time::Duration;

/// Why DDS cannot work here, if it cannot: loopback UDP must work. `QW_SKIP_DDS_TESTS=1` skips
/// on purpose.
pub fn dds_unavailable() -> Option<String> {
    if std::env::var_os("QW_SKIP_DDS_TESTS").is_some_and(|v| v != "0") {
        return Some("QW_SKIP_DDS_TESTS is set".into());
    }
    let probe = || -> std::io::Result<bool> {
        let s = UdpSocket::bind("127.0.0.1:0")?;
        s.set_read_timeout(Some(Duration::from_secs(1)))?;
        s.send_to(b"qw-dds-probe", s.local_addr()?)?;
        let mut buf = [0u8; 16];
        let (n, _) = s.recv_from(&mut buf)?;
        Ok(&buf[..n] == b"qw-dds-probe")
    };
    match probe() {
        Ok(true) => None,
        Ok(false) => Some("loopback UDP returned other bytes".into()),
        Err(e) => Some(format!(
            "loopback UDP does not work ({e}); DDS needs `lo` up (in a namespace: `ip link set lo up`)"
        )),
    }
}

/// A DDS domain for one test: separate from other tests and from other processes' default 0.
pub fn test_domain(offset: u16) -> u16 {
    100 + (std::process::id() % 50) as u16 * 2 + offset
}

/// Skips the calling test (returns from it) when DDS cannot work here, saying why.
#[macro_export]
macro_rules! require_dds {
    () => {
        if let Some(why) = common::dds::dds_unavailable() {
            eprintln!("SKIPPED (DDS unavailable): {why}");
            return;
        }
    };
}
