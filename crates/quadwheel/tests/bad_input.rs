//! Bad input to the release binary is refused, naming the file, the field and the value, and
//! nothing hangs: a pose file with bytes flipped, a world with a box kilometres away or one too
//! wide to survey, a start inside a box, zero counts.

mod common;

use common::*;
use std::path::Path;

#[test]
fn a_pose_file_with_bytes_flipped_is_refused_naming_the_record_field_and_value() {
    let dir = tmp("poses");
    let file = dir.join("p.qwposes");
    let (ok, _, e) = quadwheel(&[
        "collect-poses",
        "--count",
        "40",
        "--threads",
        "2",
        "--out",
        path(&file),
    ]);
    assert!(ok, "{e}");
    let eval = |f: &Path| {
        quadwheel(&[
            "eval",
            "recovery",
            "--config",
            "configs/recovery.toml",
            "--poses",
            path(f),
            "--trials",
            "40",
            "--threads",
            "2",
            "--json",
        ])
    };
    // 400 bytes of the records flipped (a fixed pseudo-random choice).
    let mut bytes = std::fs::read(&file).unwrap();
    let header = 12 + u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let body = bytes.len() - header;
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for _ in 0..400 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        bytes[header + (x % body as u64) as usize] ^= 0xff;
    }
    let flipped = dir.join("flipped.qwposes");
    std::fs::write(&flipped, &bytes).unwrap();
    let (ok, _, e) = eval(&flipped);
    assert!(!ok, "a corrupt pose file was scored");
    assert!(e.contains(path(&flipped)) && e.contains("record "), "{e}");
    // One NaN base height, in record 3.
    let mut bytes = std::fs::read(&file).unwrap();
    let rec = (bytes.len() - header) / 40;
    let z = header + 3 * rec + 4 + 2 * 8;
    bytes[z..z + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    let nan = dir.join("nan.qwposes");
    std::fs::write(&nan, &bytes).unwrap();
    let (ok, _, e) = eval(&nan);
    assert!(!ok && e.contains("record 3: qpos[2] is NaN"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

const HEAD: &str = "start = { x = 0.0, y = 0.0 }\ngoal = { x = 5.0, y = 0.0 }\n[[box]]\ncenter = [2.0, 3.0, 0.4]\nsize = [1.0, 1.0, 0.8]\n";

#[test]
fn far_and_huge_worlds_and_a_start_in_a_box_are_refused_at_once() {
    let dir = tmp("worlds");
    let world = |name: &str, extra: &str| {
        let f = dir.join(format!("{name}.toml"));
        std::fs::write(&f, format!("name = \"{name}\"\n{HEAD}{extra}")).unwrap();
        f
    };
    let far = world(
        "far",
        "[[box]]\ncenter = [1e12, 0.0, 0.4]\nsize = [1.0, 1.0, 0.8]\n",
    );
    let wide = world(
        "wide",
        "[[box]]\ncenter = [900.0, 0.0, 0.4]\nsize = [1.0, 1.0, 0.8]\n",
    );
    let inside = world(
        "inside",
        "[[box]]\ncenter = [0.2, 0.1, 0.4]\nsize = [1.0, 1.0, 0.8]\n",
    );
    let map = dir.join("m.qwmap");
    let t0 = std::time::Instant::now();
    for cmd in [
        &["map", "build", "--out", path(&map), "--world"][..],
        &[
            "eval",
            "nav",
            "--trials",
            "1",
            "--map",
            path(&map),
            "--world",
        ][..],
    ] {
        let e = refused(&[cmd, &[path(&far)]].concat());
        assert!(
            e.contains(path(&far))
                && e.contains("box[1].center[0]")
                && e.contains("1000000000000 m"),
            "{e}"
        );
        let e = refused(&[cmd, &[path(&inside)]].concat());
        assert!(
            e.contains(path(&inside)) && e.contains("`start`") && e.contains("inside box[1]"),
            "{e}"
        );
    }
    let e = refused(&["map", "build", "--out", path(&map), "--world", path(&wide)]);
    assert!(
        e.contains("world `wide` spans x 1.5 to 900.5 m") && e.contains("more than the 2500"),
        "{e}"
    );
    assert!(
        t0.elapsed().as_secs() < 20,
        "refused at once: {:?}",
        t0.elapsed()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn zero_counts_are_refused_naming_the_option() {
    for (args, option) in [
        (&["eval", "nav", "--trials", "0"][..], "--trials"),
        (&["eval", "localization", "--trials", "0"][..], "--trials"),
        (&["eval", "tracking", "--episodes", "0"][..], "--episodes"),
        (
            &["eval", "terrain", "--trials-per-level", "0"][..],
            "--trials-per-level",
        ),
        (&["eval", "recovery", "--trials", "0"][..], "--trials"),
        (
            &["eval", "nav-suite", "--trials-per-world", "0"][..],
            "--trials-per-world",
        ),
        (&["eval", "nav-suite", "--generate", "0"][..], "--generate"),
        (
            &["train", "recovery", "--iterations", "0"][..],
            "--iterations",
        ),
        (&["collect-poses", "--count", "0"][..], "--count"),
        (&["world", "generate", "--count", "0"][..], "--count"),
    ] {
        let e = refused(args);
        assert!(
            e.contains(&format!("invalid value '0' for '{option}")) && e.contains("at least 1"),
            "{args:?}: {e}"
        );
    }
}

#[test]
fn non_finite_and_out_of_range_config_values_are_refused_naming_the_file_field_and_value() {
    let dir = tmp("configs");
    let file = |name: &str, text: &str| {
        let f = dir.join(name);
        std::fs::write(&f, text).unwrap();
        f
    };
    let base = workspace_root().join("configs/recovery.toml");
    let base = format!("base = {:?}\n", base.canonicalize().unwrap());
    let eps_nan = file("eps-nan.toml", &format!("{base}[task]\nepsilon = nan\n"));
    let eps_zero = file("eps-zero.toml", &format!("{base}[task]\nepsilon = 0.0\n"));
    let lr = file("lr.toml", &format!("{base}[ppo]\nlearning_rate = inf\n"));
    let sup = file("sup.toml", "goal_tolerance = nan\n");
    let loc = file("loc.toml", "[registration]\nmax_residual = nan\n");
    let mppi = file("mppi.toml", "model_dt = inf\n");
    let odo = file("odo.toml", "spread_gain = -inf\n");
    let robot = std::fs::read_to_string(workspace_root().join("configs/robot.toml")).unwrap();
    let robot = file(
        "robot.toml",
        &robot.replacen("mass = ", "mass = nan # was ", 1),
    );
    let nav = |flag: &str, f: &Path| refused(&["eval", "nav", "--trials", "1", flag, path(f)]);
    for (e, f, want) in [
        (
            refused(&[
                "eval",
                "recovery",
                "--trials",
                "1",
                "--config",
                path(&eps_nan),
            ]),
            &eps_nan,
            "`task.epsilon` is NaN",
        ),
        (
            refused(&[
                "eval",
                "recovery",
                "--trials",
                "1",
                "--config",
                path(&eps_zero),
            ]),
            &eps_zero,
            "task.epsilon must be in (0, 2]",
        ),
        (
            refused(&[
                "train",
                "recovery",
                "--iterations",
                "1",
                "--config",
                path(&lr),
            ]),
            &lr,
            "`ppo.learning_rate` is inf",
        ),
        (
            nav("--supervisor-config", &sup),
            &sup,
            "`goal_tolerance` is NaN",
        ),
        (
            nav("--localizer-config", &loc),
            &loc,
            "`registration.max_residual` is NaN",
        ),
        (nav("--mppi-config", &mppi), &mppi, "`model_dt` is inf"),
        (
            nav("--odometry-config", &odo),
            &odo,
            "`spread_gain` is -inf",
        ),
        (
            refused(&["--robot", path(&robot), "eval", "nav", "--trials", "1"]),
            &robot,
            "`trunk.mass` is NaN",
        ),
    ] {
        assert!(e.contains(path(f)) && e.contains(want), "{want}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
