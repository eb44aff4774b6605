//! Localization through a fall in `eval nav --push`: the estimate must not fly off while the
//! robot lies fallen (vision gated, position held from the fall on), and RELOCALIZE must wait for
//! a relocalisation before NAVIGATE resumes.

use quadwheel_eval::mapbuild::{build_prior_map, MapBuildConfig};
use quadwheel_eval::nav::{eval_nav, NavEvalConfig, ScriptedStandUp};
use quadwheel_eval::nav_tracker::WheelTracker;
use quadwheel_nav::Mode;
use quadwheel_robot::{RobotConfig, World};

#[test]
fn pushed_trial_keeps_the_estimate_near_and_relocalises_before_navigating() {
    let world = World::default_world();
    let (map, _) =
        build_prior_map(&world, &MapBuildConfig::default()).expect("the prior map builds");
    let tracker = quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    // One second lying fallen (50 Hz control ticks).
    let rec = quadwheel_eval::nav::NavRecovery::Scripted(ScriptedStandUp::new(50));
    let r = eval_nav(
        &world,
        &map,
        &tracker,
        Some(&rec),
        &NavEvalConfig::default(),
        1,
        true,
        5,
    )
    .expect("eval runs");
    let t = &r.per_trial[0];
    let pushed = t.pushed_at_s.expect("pushed");
    let resumed = t
        .modes
        .iter()
        .find(|m| m.from == Mode::Relocalize && m.to == Mode::Navigate)
        .map(|m| m.time_s);
    let upright = t
        .modes
        .iter()
        .find(|m| m.from == Mode::Recover)
        .map(|m| m.time_s);
    let worst = |t0: f64, t1: f64| {
        t.loc_error
            .iter()
            .filter(|e| e[0] >= t0 && e[0] < t1)
            .fold(0.0f64, |a, e| a.max(e[1]))
    };
    let (before, during, after) = (
        worst(1.0, pushed),
        worst(pushed, resumed.unwrap_or(f64::INFINITY)),
        worst(resumed.unwrap_or(f64::INFINITY), f64::INFINITY),
    );
    eprintln!(
        "{:?} t {:.1}s loc rmse {:.3} m; pushed {pushed:.2} s, upright {upright:?}, NAVIGATE again \
         {resumed:?}; worst error before {before:.3}, fallen {during:.3}, after {after:.3} m; \
         relocalisations {}; modes {:?}",
        t.failure, t.time_s, t.loc_rmse_m, t.loc_relocalizations, t.modes
    );
    assert_eq!(r.falls, 1);
    assert_eq!(r.success_rate, 1.0, "{:?}", t.failure);
    // RELOCALIZE waited for a relocalisation (not for "not lost yet").
    assert!(t.loc_relocalizations >= 1, "{t:?}");
    let (up, back) = (
        upright.expect("stood up"),
        resumed.expect("navigated again"),
    );
    assert!(
        back > up && back < up + 3.0,
        "upright {up}, navigating {back}"
    );
    // Fallen, the estimate stays within the slide of the push (it flew 5-8 m off before).
    assert!(during < 2.0, "error while fallen {during}");
    assert!(after < 0.1, "error after relocalising {after}");
    assert!(before < 0.1, "error before the push {before}");
    assert!(t.loc_rmse_m < 0.5, "{}", t.loc_rmse_m);
    // `eval nav --json` carries the trial's line: the same stand-up and relocalisation times.
    let json = serde_json::to_value(&r).expect("serialises");
    let line = &json["trial_summaries"][0];
    assert_eq!(r.trial_summaries.len(), 1);
    assert_eq!(line["stood_up_at_s"].as_f64(), Some(up), "{line}");
    assert_eq!(line["relocalized_at_s"].as_f64(), Some(back), "{line}");
    assert_eq!(line["success"].as_bool(), Some(true), "{line}");
}
