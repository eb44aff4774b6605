mod common;
use common::*;
use quadwheel_rl::policy::Policy;
use quadwheel_rl::trainer::{Trainer, TrainerOptions};
use quadwheel_rl::{PolicyLayout, Term, VecEnv};

fn trained(dir: &std::path::Path, hidden: Vec<usize>) -> Trainer<PointMass> {
    trained_with(dir, hidden, false)
}

fn trained_with(
    dir: &std::path::Path,
    hidden: Vec<usize>,
    empirical_normalization: bool,
) -> Trainer<PointMass> {
    trained_with_seed(dir, hidden, empirical_normalization, 4)
}

fn trained_with_seed(
    dir: &std::path::Path,
    hidden: Vec<usize>,
    empirical_normalization: bool,
    seed: u64,
) -> Trainer<PointMass> {
    trained_point_mass(dir, hidden, empirical_normalization, seed)
}

fn err_of<T>(r: Result<T, quadwheel_rl::RlError>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => {
            eprintln!("refused: {e}");
            e.to_string()
        }
    }
}

#[test]
fn policy_roundtrip_and_mean_action() {
    let dir = tmp_dir("policy-ok");
    let t = trained(&dir, vec![32, 16]);
    let layout = t.env.layout();
    let mut p = Policy::load(&dir.join("policy.safetensors"), &layout).unwrap();
    assert_eq!(p.sizes(), &[4, 32, 16, 2]);
    assert_eq!(p.iteration(), 2);
    let obs = [0.3f32, -0.2, 0.1, 0.05, -1.0, 0.5, 0.0, 0.2];
    // batch 2 equals two batch-1 calls and the training actor's mean
    let mut a2 = [0.0f32; 4];
    p.act(&obs, &mut a2);
    let mut a1 = [0.0f32; 2];
    p.act(&obs[4..], &mut a1);
    assert!((a1[0] - a2[2]).abs() < 1e-6 && (a1[1] - a2[3]).abs() < 1e-6);
    let mut actor = t.ppo.actor.clone_box();
    let mu = actor.forward(&obs, 2).to_vec();
    for i in 0..4 {
        assert!(
            (mu[i] - a2[i]).abs() < 1e-6,
            "policy file action differs from trainer actor"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_policy_files_are_refused_by_name() {
    let dir = tmp_dir("policy-bad");
    let t = trained(&dir, vec![32, 16]);
    let layout = t.env.layout();
    let path = dir.join("policy.safetensors");
    // truncated
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = err_of(Policy::load(&cut, &layout));
    assert!(e.contains("truncated"), "{e}");
    // other observation layout: a term renamed, a term resized, an action term missing
    let mut other = layout.clone();
    other.obs_terms[1] = Term::new("base_lin_vel", 2);
    let e = err_of(Policy::load(&path, &other));
    assert!(
        e.contains("observation term 1") && e.contains("base_lin_vel") && e.contains("velocity"),
        "{e}"
    );
    let mut other = layout.clone();
    other.obs_terms[0].size = 3;
    let e = err_of(Policy::load(&path, &other));
    assert!(e.contains("goal_offset"), "{e}");
    let other = PolicyLayout {
        action_terms: vec![Term::new("force", 2), Term::new("wheel_vel", 4)],
        ..layout.clone()
    };
    let e = err_of(Policy::load(&path, &other));
    assert!(
        e.contains("action term 1") && e.contains("wheel_vel"),
        "{e}"
    );
    // other network shape
    let e = err_of(Policy::load_expecting(&path, &layout, &[512, 256, 128]));
    assert!(e.contains("network shape") && e.contains("[32, 16]"), "{e}");
    // a checkpoint's actor is checked the same way
    let ckpt = dir.join("model_2.safetensors");
    let e = err_of(Policy::load_expecting(&ckpt, &layout, &[512, 256, 128]));
    assert!(e.contains("network shape") && e.contains("[32, 16]"), "{e}");
    let mut other = layout.clone();
    other.obs_terms[0].size = 3;
    let e = err_of(Policy::load(&ckpt, &other));
    assert!(e.contains("goal_offset"), "{e}");
    // a file that is neither
    let stray = dir.join("train_log.csv");
    assert!(Policy::load(&stray, &layout).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `src` with value `index` of tensor `name` (f32) set to `value`, written to `dst`.
fn with_value(src: &std::path::Path, dst: &std::path::Path, name: &str, index: usize, value: f32) {
    let mut bytes = std::fs::read(src).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let start = header[name]["data_offsets"][0].as_u64().unwrap() as usize + 8 + n + 4 * index;
    bytes[start..start + 4].copy_from_slice(&value.to_le_bytes());
    std::fs::write(dst, bytes).unwrap();
}

#[test]
fn non_finite_weights_are_refused_naming_the_file_and_tensor() {
    let dir = tmp_dir("policy-nan");
    let t = trained(&dir, vec![32, 16]);
    let layout = t.env.layout();
    let bad = dir.join("nan.safetensors");
    with_value(
        &dir.join("policy.safetensors"),
        &bad,
        "actor.1.weight",
        5,
        f32::NAN,
    );
    let e = err_of(Policy::load(&bad, &layout));
    assert!(
        e.contains(&bad.display().to_string())
            && e.contains("tensor 'actor.1.weight': value [5] is NaN"),
        "{e}"
    );
    // A checkpoint's actor too, and an infinity.
    let bad = dir.join("inf.safetensors");
    with_value(
        &dir.join("model_2.safetensors"),
        &bad,
        "actor",
        0,
        f32::INFINITY,
    );
    let e = err_of(Policy::load(&bad, &layout));
    assert!(e.contains("tensor 'actor': value [0] is inf"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_loads_as_the_policy_it_holds() {
    for norm in [false, true] {
        let dir = tmp_dir(&format!("policy-from-ckpt-{norm}"));
        same_actions_from_checkpoint_and_policy(&dir, norm);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

fn same_actions_from_checkpoint_and_policy(dir: &std::path::Path, norm: bool) {
    let t = trained_with(dir, vec![32, 16], norm);
    let layout = t.env.layout();
    let mut from_policy = Policy::load(&dir.join("policy.safetensors"), &layout).unwrap();
    let mut from_ckpt = Policy::load(&dir.join("model_2.safetensors"), &layout).unwrap();
    let exported = dir.join("exported.safetensors");
    let it =
        quadwheel_rl::trainer::export_policy(&dir.join("model_2.safetensors"), &exported).unwrap();
    assert_eq!(it, 2);
    let mut from_export = Policy::load(&exported, &layout).unwrap();
    assert!(quadwheel_rl::trainer::export_policy(&exported, &dir.join("x.safetensors")).is_err());
    // Weight averaging: one checkpoint twice is that checkpoint ((x + x) / 2 == x exactly); with
    // empirical normalisation it is refused, the normalisers of two checkpoints would differ.
    let ck = dir.join("model_2.safetensors");
    let twice = dir.join("twice.safetensors");
    let averaged = quadwheel_rl::trainer::export_policy_averaged(&[ck.clone(), ck.clone()], &twice);
    if norm {
        let e = err_of(averaged);
        assert!(e.contains("empirical normalisation"), "{e}");
    } else {
        assert_eq!(averaged.unwrap(), 2);
        let mut from_twice = Policy::load(&twice, &layout).unwrap();
        let obs = [0.3f32, -0.2, 0.1, 0.05, -1.0, 0.5, 0.0, 0.2];
        let (mut x, mut y) = ([0.0f32; 4], [0.0f32; 4]);
        from_twice.act(&obs, &mut x);
        from_export.act(&obs, &mut y);
        assert_eq!(
            x, y,
            "the mean of one checkpoint with itself is that checkpoint"
        );
    }
    assert_eq!(from_ckpt.sizes(), from_policy.sizes());
    assert_eq!(from_ckpt.iteration(), 2);
    let obs = [0.3f32, -0.2, 0.1, 0.05, -1.0, 0.5, 0.0, 0.2];
    let (mut a, mut b, mut c) = ([0.0f32; 4], [0.0f32; 4], [0.0f32; 4]);
    from_policy.act(&obs, &mut a);
    from_ckpt.act(&obs, &mut b);
    from_export.act(&obs, &mut c);
    assert_eq!(a, c, "exported policy file acts as the trainer's");
    for i in 0..4 {
        assert!(
            (a[i] - b[i]).abs() < 1e-6,
            "normalisation {norm}, action {i}: {} vs {}",
            a[i],
            b[i]
        );
    }
}

#[test]
fn bad_checkpoints_are_refused_by_name() {
    let dir = tmp_dir("ckpt-bad");
    let _t = trained(&dir, vec![32, 16]);
    let ckpt = dir.join("model_2.safetensors");
    let bytes = std::fs::read(&ckpt).unwrap();
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    let e = err_of(Trainer::resume(
        PointMass::new(8, 2),
        &cut,
        None,
        TrainerOptions::default(),
    ));
    assert!(e.contains("truncated"), "{e}");
    // other network shape in the config
    let cfg = quadwheel_rl::PpoConfig {
        actor_hidden: vec![64, 64],
        critic_hidden: vec![32, 16],
        ..small_config(4)
    };
    let e = err_of(Trainer::resume(
        PointMass::new(8, 2),
        &ckpt,
        Some(cfg),
        TrainerOptions::default(),
    ));
    assert!(
        e.contains("network shape differs") && e.contains("[64, 64]"),
        "{e}"
    );
    // another env count is taken (the envs start afresh; see tests/resume.rs)
    assert!(Trainer::resume(PointMass::new(4, 2), &ckpt, None, TrainerOptions::default()).is_ok());
    // other layout
    let e = err_of(Trainer::resume(
        Renamed(PointMass::new(8, 2)),
        &ckpt,
        None,
        TrainerOptions::default(),
    ));
    assert!(
        e.contains("critic observation term 2") && e.contains("friction"),
        "{e}"
    );
    // a policy file is not a checkpoint
    let e = err_of(Trainer::resume(
        PointMass::new(8, 2),
        &dir.join("policy.safetensors"),
        None,
        TrainerOptions::default(),
    ));
    assert!(e.contains("not a training checkpoint"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The point mass with its privileged term renamed.
struct Renamed(PointMass);
impl VecEnv for Renamed {
    fn num_envs(&self) -> usize {
        self.0.num_envs()
    }
    fn layout(&self) -> PolicyLayout {
        let mut l = self.0.layout();
        l.critic_obs_terms[2] = Term::new("friction", 1);
        l
    }
    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]) {
        self.0.observe(obs, critic_obs)
    }
    fn step(&mut self, actions: &[f32], out: &mut quadwheel_rl::StepResult) {
        self.0.step(actions, out)
    }
}

#[test]
fn policy_file_carries_the_observation_normaliser() {
    let dir = tmp_dir("policy-norm");
    let cfg = quadwheel_rl::PpoConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        empirical_normalization: true,
        ..small_config(9)
    };
    let mut t = Trainer::new(
        PointMass::new(8, 3),
        cfg,
        TrainerOptions {
            out_dir: Some(dir.clone()),
        },
    )
    .unwrap();
    t.run(2, |_| {}).unwrap();
    let mut p = Policy::load(&dir.join("policy.safetensors"), &t.env.layout()).unwrap();
    let obs = [0.7f32, -0.4, 0.3, -0.1];
    let mut a = [0.0f32; 2];
    p.act(&obs, &mut a);
    // trainer side: normalise with the learner's statistics, then the actor's mean
    let mut x = obs.to_vec();
    t.ppo.obs_norm.as_ref().unwrap().apply(&mut x);
    assert!(
        x.iter().zip(&obs).any(|(n, o)| (n - o).abs() > 1e-3),
        "normaliser is the identity"
    );
    let mut actor = t.ppo.actor.clone_box();
    let mu = actor.forward(&x, 1).to_vec();
    for i in 0..2 {
        assert!(
            (mu[i] - a[i]).abs() < 1e-5,
            "action {i}: policy {} vs trainer {}",
            a[i],
            mu[i]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn averaged_export_is_the_mean_of_the_actors_and_refuses_another_network() {
    let dir = tmp_dir("policy-average");
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
    for d in [&a, &b, &c] {
        std::fs::create_dir_all(d).unwrap();
    }
    trained_with_seed(&a, vec![32, 16], false, 4);
    trained_with_seed(&b, vec![32, 16], false, 5);
    trained_with_seed(&c, vec![16], false, 4);
    let (ca, cb) = (a.join("model_2.safetensors"), b.join("model_2.safetensors"));
    let avg = dir.join("avg.safetensors");
    quadwheel_rl::trainer::export_policy_averaged(&[ca.clone(), cb.clone()], &avg).unwrap();
    let (pa, pb) = (dir.join("pa.safetensors"), dir.join("pb.safetensors"));
    quadwheel_rl::trainer::export_policy(&ca, &pa).unwrap();
    quadwheel_rl::trainer::export_policy(&cb, &pb).unwrap();
    let tensor = |p: &std::path::Path, name: &str| -> Vec<f32> {
        let bytes = std::fs::read(p).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        st.tensor(name)
            .unwrap()
            .data()
            .chunks_exact(4)
            .map(|x| f32::from_le_bytes([x[0], x[1], x[2], x[3]]))
            .collect()
    };
    for name in ["actor.0.weight", "actor.1.bias", "actor.2.weight"] {
        let (x, y, m) = (tensor(&pa, name), tensor(&pb, name), tensor(&avg, name));
        assert_ne!(x, y, "{name}: two seeds give two actors");
        for i in 0..m.len() {
            assert!((m[i] - 0.5 * (x[i] + y[i])).abs() < 1e-6, "{name}[{i}]");
        }
    }
    let e = err_of(quadwheel_rl::trainer::export_policy_averaged(
        &[ca, c.join("model_2.safetensors")],
        &dir.join("bad.safetensors"),
    ));
    assert!(
        e.contains("another network") && e.contains("c/model_2"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_task_record_travels_from_the_run_to_its_checkpoints_policy_and_exports() {
    let dir = tmp_dir("task-meta");
    let mut t = trained(&dir, vec![8]);
    let layout = t.env.layout();
    // Written before the record existed (or by a task that keeps none): empty.
    assert!(Policy::load(&dir.join("policy.safetensors"), &layout)
        .unwrap()
        .task_meta()
        .is_empty());
    let mut meta = quadwheel_rl::trainer::TaskMeta::new();
    meta.insert("robot".into(), "heavy-w1".into());
    meta.insert("robot_hash".into(), "00000000000000ff".into());
    t.set_task_meta(meta.clone());
    let (ckpt, policy) = (dir.join("ckpt.safetensors"), dir.join("p.safetensors"));
    t.save_checkpoint(&ckpt).unwrap();
    t.save_policy(&policy).unwrap();
    assert_eq!(Policy::load(&policy, &layout).unwrap().task_meta(), &meta);
    assert_eq!(Policy::load(&ckpt, &layout).unwrap().task_meta(), &meta);
    let exported = dir.join("exported.safetensors");
    quadwheel_rl::trainer::export_policy(&ckpt, &exported).unwrap();
    assert_eq!(Policy::load(&exported, &layout).unwrap().task_meta(), &meta);
    // A resumed run carries its checkpoint's record on.
    let resumed = Trainer::resume(
        PointMass::new(8, 2),
        &ckpt,
        None,
        TrainerOptions { out_dir: None },
    )
    .unwrap();
    assert_eq!(resumed.task_meta(), &meta);
    // Checkpoints of two robots are not averaged into one policy.
    let mut other = meta.clone();
    other.insert("robot_hash".into(), "00000000000000ee".into());
    t.set_task_meta(other);
    let ckpt2 = dir.join("ckpt2.safetensors");
    t.save_checkpoint(&ckpt2).unwrap();
    let e = err_of(quadwheel_rl::trainer::export_policy_averaged(
        &[ckpt, ckpt2],
        &dir.join("mean.safetensors"),
    ));
    assert!(e.contains("task record"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The point mass whose actor also sees its velocity a second time (a stand-in for a history term).
struct Widened(PointMass);
impl VecEnv for Widened {
    fn num_envs(&self) -> usize {
        self.0.num_envs()
    }
    fn layout(&self) -> PolicyLayout {
        let mut l = self.0.layout();
        l.obs_terms.push(Term::new("velocity_again", 2));
        l
    }
    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]) {
        let n = self.0.num_envs();
        let mut narrow = vec![0.0; 4 * n];
        self.0.observe(&mut narrow, critic_obs);
        for e in 0..n {
            obs[6 * e..6 * e + 4].copy_from_slice(&narrow[4 * e..4 * e + 4]);
            obs[6 * e + 4] = narrow[4 * e + 2];
            obs[6 * e + 5] = narrow[4 * e + 3];
        }
    }
    fn save_state(&self) -> Option<Vec<u8>> {
        self.0.save_state()
    }
    fn load_state(&mut self, state: &[u8]) -> Result<(), String> {
        self.0.load_state(state)
    }
    fn step(&mut self, actions: &[f32], out: &mut quadwheel_rl::StepResult) {
        self.0.step(actions, out)
    }
}

#[test]
fn widened_checkpoint_acts_as_the_original_and_resumes() {
    let dir = tmp_dir("widen");
    trained(&dir, vec![16, 8]);
    let ckpt = dir.join("model_2.safetensors");
    let wide = dir.join("wide.safetensors");
    let wide_layout = Widened(PointMass::new(8, 2)).layout();
    let dims = quadwheel_rl::trainer::widen_checkpoint_obs(&ckpt, &wide_layout, &wide).unwrap();
    assert_eq!(dims, (4, 6));
    // The new inputs start at weight zero: whatever they hold, the action is the original's.
    let wide_policy = dir.join("wide-policy.safetensors");
    quadwheel_rl::trainer::export_policy(&wide, &wide_policy).unwrap();
    let mut narrow = Policy::load(
        &dir.join("policy.safetensors"),
        &PointMass::new(1, 2).layout(),
    )
    .unwrap();
    let mut widened = Policy::load(&wide_policy, &wide_layout).unwrap();
    let (mut a, mut b) = ([0.0f32; 2], [0.0f32; 2]);
    narrow.act(&[0.7, -0.4, 0.3, -0.1], &mut a);
    widened.act(&[0.7, -0.4, 0.3, -0.1, 5.0, -3.0], &mut b);
    for i in 0..2 {
        assert!(
            (a[i] - b[i]).abs() < 1e-6,
            "action {i}: {} vs {}",
            a[i],
            b[i]
        );
    }
    // It resumes at the checkpoint's iteration and trains on.
    let mut t = Trainer::resume(
        Widened(PointMass::new(8, 2)),
        &wide,
        None,
        TrainerOptions::default(),
    )
    .unwrap();
    t.run(3, |_| {}).unwrap();
    assert!(t.ppo.actor.params().iter().all(|x| x.is_finite()));
    // A layout that changes the critic (or drops an actor term) is refused.
    let e = err_of(quadwheel_rl::trainer::widen_checkpoint_obs(
        &ckpt,
        &Renamed(PointMass::new(8, 2)).layout(),
        &dir.join("bad.safetensors"),
    ));
    assert!(e.contains("cannot widen"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
