//! The kidnapped robot ([`quadwheel_loc::bench::kidnap_run`]): carried 6 m down a 14 m hall
//! (translated, unseen by the IMU) while tracking. The local relocalisation search (within
//! `max_radius` = 2.5 m of where it was lost) cannot find it; with the global search
//! (`relocalization.global_after`) the seeds spread over the map's extent do, and the estimate
//! comes back to the truth.

use quadwheel_loc::bench::{kidnap_run, KIDNAP_AT, KIDNAP_SPLIT};

#[test]
fn a_global_search_finds_a_robot_carried_beyond_the_local_search() {
    let on = kidnap_run(KIDNAP_SPLIT, 11);
    eprintln!("global search: {on:?}");
    let at = on.relocalized_at.expect("relocalised");
    assert!(
        at > KIDNAP_AT && at < KIDNAP_AT + 3.0,
        "relocalised at {at} s"
    );
    assert!(on.final_error_m < 0.1, "final error {} m", on.final_error_m);
    // Without it the search stays within 2.5 m of where the robot was lost, 6 m off.
    let off = kidnap_run(0, 11);
    eprintln!("local search only: {off:?}");
    assert!(
        off.final_error_m > 1.0,
        "local search only: final error {} m",
        off.final_error_m
    );
}
