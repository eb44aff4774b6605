//! Two ros2-client participants in one process exchange a `sensor_msgs/Image` and a
//! `geometry_msgs/Twist` over DDS (real RTPS over UDP).
//!
//! Needs loopback UDP (RustDDS finds same-host participants by unicast to 127.0.0.1, no
//! multicast needed); skipped with a message when `lo` is down (see `common::dds`). To keep DDS
//! traffic off the host's network, run it in a namespace with only `lo`:
//! `unshare -n sh -c 'ip link set lo up; cargo test -p quadwheel-ros2 --test dds_loopback'`
//! (`scripts/ros2/test-dds.sh` does that for every DDS test).

mod common;

use std::time::{Duration, Instant};

use quadwheel_ros2::msgs::{Header, Image, Time, Twist, Vector3};
use quadwheel_ros2::node::{advertise, reliable_qos, sensor_qos, subscribe};
use quadwheel_ros2::NodeParams;
use ros2_client::qos::Durability;

fn node(domain: u16, name: &str) -> (ros2_client::Context, ros2_client::Node) {
    let params = NodeParams {
        domain_id: domain,
        dds_interfaces: vec!["127.0.0.1".into()],
        node_name: name.into(),
        ..NodeParams::default()
    };
    quadwheel_ros2::node::make_node(&params).expect("a DDS participant and node")
}

#[test]
fn image_and_twist_cross_dds_between_two_participants() {
    require_dds!();
    let domain = common::dds::test_domain(0);
    let (_ctx_a, mut a) = node(domain, "loopback_pub");
    let (_ctx_b, mut b) = node(domain, "loopback_sub");
    let img_pub = advertise::<Image>(&mut a, "/test/image", reliable_qos(5, Durability::Volatile))
        .expect("image publisher");
    let tw_pub = advertise::<Twist>(
        &mut a,
        "/test/cmd_vel",
        reliable_qos(5, Durability::Volatile),
    )
    .expect("twist publisher");
    // Best effort on the image (as the node subscribes sensors), reliable on the twist.
    let img_sub = subscribe::<Image>(&mut b, "/test/image", sensor_qos(5)).expect("image sub");
    let tw_sub = subscribe::<Twist>(
        &mut b,
        "/test/cmd_vel",
        reliable_qos(5, Durability::Volatile),
    )
    .expect("twist sub");

    let image = Image {
        header: Header::new(Time { sec: 7, nanosec: 8 }, "camera_depth_optical_frame"),
        height: 120,
        width: 160,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: 320,
        data: (0..160 * 120 * 2).map(|i| (i % 253) as u8).collect(),
    };
    let twist = Twist {
        linear: Vector3::new(0.4, -0.1, 0.0),
        angular: Vector3::new(0.0, 0.0, 0.25),
    };
    let t0 = Instant::now();
    let (mut got_img, mut got_tw) = (None, None);
    let mut sent = 0;
    while t0.elapsed() < Duration::from_secs(20) && (got_img.is_none() || got_tw.is_none()) {
        // Samples written before discovery matched are lost (volatile): keep sending.
        let _ = img_pub.publish(image.clone());
        let _ = tw_pub.publish(twist);
        sent += 1;
        for _ in 0..10 {
            std::thread::sleep(Duration::from_millis(10));
            if let Ok(Some((m, _))) = img_sub.take() {
                got_img = Some(m);
            }
            if let Ok(Some((m, _))) = tw_sub.take() {
                got_tw = Some(m);
            }
        }
    }
    eprintln!(
        "after {:.2} s and {sent} sends: image {}, twist {}",
        t0.elapsed().as_secs_f64(),
        got_img.is_some(),
        got_tw.is_some()
    );
    assert_eq!(
        got_img.as_ref(),
        Some(&image),
        "the image crossed DDS intact"
    );
    assert_eq!(got_tw, Some(twist), "the twist crossed DDS intact");
}
