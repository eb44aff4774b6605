//! Scan-to-map registration: align a depth frame's back-projected points with a prior map's signed
//! distance field. Point-to-plane in the field's sense: the residual of a point is the signed
//! distance at its transformed position, its Jacobian comes from the field's gradient. A robust
//! (Huber / Cauchy) Levenberg-Marquardt over right se(3) increments of `T_world_body`, with a fitness
//! report that says when the alignment is not to be trusted (no surfaces, poor overlap, degenerate
//! geometry) so that such a frame is skipped instead of becoming a jump.

use crate::se3::boxplus;
use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, SymmetricEigen, Vector6};
use quadwheel_map::{DepthImage, SignedDistanceField};
use serde::{Deserialize, Serialize};

/// Robust loss on the point residual (m), applied by iteratively reweighted least squares.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RobustLoss {
    /// Plain least squares.
    None,
    /// Huber: quadratic within `delta` (m), linear beyond.
    Huber {
        /// Transition (m).
        delta: f64,
    },
    /// Cauchy (Lorentzian) with scale `c` (m).
    Cauchy {
        /// Scale (m).
        c: f64,
    },
}

impl RobustLoss {
    /// IRLS weight `rho'(r) / r`.
    #[inline]
    pub fn weight(&self, r: f64) -> f64 {
        match *self {
            RobustLoss::None => 1.0,
            RobustLoss::Huber { delta } => {
                let a = r.abs();
                if a <= delta {
                    1.0
                } else {
                    delta / a
                }
            }
            RobustLoss::Cauchy { c } => 1.0 / (1.0 + (r / c) * (r / c)),
        }
    }

    /// The loss `rho(r)` (with `rho(r) ~ r^2 / 2` near 0).
    #[inline]
    pub fn cost(&self, r: f64) -> f64 {
        match *self {
            RobustLoss::None => 0.5 * r * r,
            RobustLoss::Huber { delta } => {
                let a = r.abs();
                if a <= delta {
                    0.5 * r * r
                } else {
                    delta * (a - 0.5 * delta)
                }
            }
            RobustLoss::Cauchy { c } => 0.5 * c * c * (1.0 + (r / c) * (r / c)).ln(),
        }
    }
}

/// Registration settings and the thresholds of the `trusted` verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegistrationConfig {
    /// Target number of points taken from a frame (uniform pixel-grid subsampling of valid returns).
    pub max_points: usize,
    /// Returns nearer than this are ignored (m).
    pub min_range: f64,
    /// Returns farther than this are ignored (m).
    pub max_range: f64,
    /// Levenberg-Marquardt iterations at most.
    pub max_iterations: usize,
    /// Robust loss.
    pub loss: RobustLoss,
    /// Expected depth noise: standard deviation at 1 m range (m), growing with range^2
    /// (stereo-like). A point counts as an inlier within `inlier_threshold + sigma(range)`, so
    /// far, noisy structure is not mistaken for misalignment. 0 = a fixed threshold.
    pub depth_sigma_at_1m: f64,
    /// Points with |residual| above this (m) are outliers (no pull, constant cost).
    pub max_residual: f64,
    /// Points with |residual| below this (m, plus the range-dependent noise allowance) count as
    /// inliers in the fitness.
    pub inlier_threshold: f64,
    /// Initial LM damping (relative to the Hessian diagonal).
    pub lm_lambda: f64,
    /// Levenberg-Marquardt step acceptance (refuse steps that raise the robust cost). Off = plain
    /// damped Gauss-Newton/IRLS, which copes better with the cost's discontinuities (points entering
    /// and leaving the gates).
    pub lm_accept_test: bool,
    /// Converged when the step is below this (translation m; rotation rad times 1 m).
    pub convergence_step: f64,
    /// Trusted only with at least this many points where the field is known.
    pub min_valid_points: usize,
    /// Trusted only with at least this inlier ratio (inliers / valid points).
    pub min_inlier_ratio: f64,
    /// Structure points: points whose field gradient is more horizontal than this (|n_z| below it,
    /// world frame): walls and obstacle sides, the points that fix x, y and yaw. A floor-dominated
    /// frame can have a high overall inlier ratio while sliding in the plane; the structure inlier
    /// ratio catches that.
    pub structure_max_nz: f64,
    /// Trusted only with at least this many structure points.
    pub min_structure_points: usize,
    /// Trusted only with at least this structure inlier ratio.
    pub min_structure_inlier_ratio: f64,
    /// Trusted only with the inliers' RMS residual below this (m).
    pub max_rms: f64,
    /// Trusted only with the (range-scaled) Hessian condition number below this.
    pub max_condition: f64,
    /// Degeneracy-aware solving (Zhang, Kaess and Singh, "On degeneracy of optimization-based state
    /// estimation problems", ICRA 2016): eigen-directions of the range-scaled Hessian whose
    /// eigenvalue is below `largest / degenerate_condition` are unobserved by the frame. The solver
    /// does not move along them (the result keeps the initial guess there, e.g. the filter's
    /// prediction) and the covariance carries no information along them, so a filter is corrected
    /// only where the frame constrains the pose (a single wall: not along it; a frame without the
    /// floor: not in height). Infinite = off (every direction is solved, weakly constrained ones
    /// with their inverse-Hessian variance).
    pub degenerate_condition: f64,
    /// A point whose field gradient points away from the camera by more than this cosine (its
    /// nearest surface is a back face: it fell through a thin wall) is treated as an outlier.
    /// Visible surfaces face the camera. Set to a value below -1 to disable.
    pub min_facing_cosine: f64,
    /// Floor on the per-point residual standard deviation used for the covariance (m).
    pub point_sigma: f64,
    /// Multiplies the Gauss-Newton covariance (neighbouring pixels' errors are correlated).
    pub covariance_inflation: f64,
    /// Floor on the reported translation standard deviation (m): map and model error.
    pub min_translation_std: f64,
    /// Floor on the reported rotation standard deviation (rad).
    pub min_rotation_std: f64,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        Self {
            max_points: 1200,
            min_range: 0.15,
            max_range: 5.0,
            max_iterations: 15,
            loss: RobustLoss::Huber { delta: 0.02 },
            depth_sigma_at_1m: 0.003,
            max_residual: 0.3,
            inlier_threshold: 0.04,
            lm_lambda: 1e-4,
            lm_accept_test: true,
            convergence_step: 5e-5,
            min_valid_points: 100,
            min_inlier_ratio: 0.8,
            structure_max_nz: 0.7,
            min_structure_points: 40,
            min_structure_inlier_ratio: 0.75,
            max_rms: 0.03,
            max_condition: 2e3,
            degenerate_condition: f64::INFINITY,
            min_facing_cosine: -0.2,
            point_sigma: 0.005,
            covariance_inflation: 20.0,
            min_translation_std: 0.008,
            min_rotation_std: 0.003,
        }
    }
}

/// Why a registration is (not) trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FitnessVerdict {
    /// Good alignment.
    Trusted,
    /// Too few points on known surfaces (empty frame, looking at the sky, outside the map).
    TooFewPoints,
    /// Too few inliers: poor overlap or a wrong alignment.
    LowInlierRatio,
    /// Inliers' RMS residual too large.
    HighResidual,
    /// The geometry does not constrain all six degrees of freedom (a floor, a single wall, a corridor).
    Degenerate,
    /// The solver produced a non-finite pose.
    Diverged,
}

/// How good an alignment is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fitness {
    /// Points used (after subsampling and range limits).
    pub points: usize,
    /// Points where the field is known at the final pose.
    pub valid_points: usize,
    /// Valid points with |residual| below the inlier threshold.
    pub inliers: usize,
    /// `inliers / valid_points` (0 without valid points).
    pub inlier_ratio: f64,
    /// Valid points on structure (walls, obstacle sides; see `RegistrationConfig::structure_max_nz`).
    pub structure_points: usize,
    /// Inlier ratio among the structure points (0 without any).
    pub structure_inlier_ratio: f64,
    /// RMS residual of the inliers (m).
    pub rms_residual: f64,
    /// Condition number of the range-scaled 6x6 Gauss-Newton Hessian (infinite when singular).
    pub condition_number: f64,
    /// Smallest eigenvalue of the range-scaled Hessian, per valid point.
    pub min_eigenvalue: f64,
    /// Eigen-directions left unobserved (see `RegistrationConfig::degenerate_condition`), 0-6.
    pub unobserved_directions: usize,
    /// LM iterations run.
    pub iterations: usize,
    /// Whether the step fell below the convergence threshold.
    pub converged: bool,
    /// The verdict.
    pub verdict: FitnessVerdict,
    /// `verdict == Trusted`.
    pub trusted: bool,
}

impl Fitness {
    /// The fitness of a frame that was not registered (`points` extracted, none used): verdict
    /// `TooFewPoints`, not trusted. E.g. a frame taken while the robot lies fallen.
    pub fn not_registered(points: usize) -> Self {
        Self {
            points,
            valid_points: 0,
            inliers: 0,
            inlier_ratio: 0.0,
            structure_points: 0,
            structure_inlier_ratio: 0.0,
            rms_residual: f64::INFINITY,
            condition_number: f64::INFINITY,
            min_eigenvalue: 0.0,
            unobserved_directions: 6,
            iterations: 0,
            converged: false,
            verdict: FitnessVerdict::TooFewPoints,
            trusted: false,
        }
    }
}

/// Result of one registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationResult {
    /// Refined `T_world_body` (equal to the initial guess when nothing could be done).
    pub pose: Isometry3<f64>,
    /// Fitness report.
    pub fitness: Fitness,
    /// Pose covariance over `[dp world, dtheta body]` (meaningful when trusted).
    pub covariance: Matrix6<f64>,
    /// The robust Gauss-Newton information matrix over right increments `(rho, phi)` (body frame).
    pub information: Matrix6<f64>,
}

/// Back-project a depth frame into body-frame points: valid returns within the range limits,
/// subsampled on a uniform pixel grid whose stride is chosen from the count of valid returns so that
/// about `cfg.max_points` remain. `body_cam` is `T_body_cam` (optical frame to body).
pub fn extract_points(
    depth: &DepthImage,
    body_cam: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> Vec<Point3<f64>> {
    let intr = &depth.intrinsics;
    let (w, h) = (intr.width, intr.height);
    if w == 0 || h == 0 || depth.depth.len() < w * h || cfg.max_points == 0 {
        return Vec::new();
    }
    let (lo, hi) = (cfg.min_range as f32, cfg.max_range as f32);
    let ok = |z: f32| z.is_finite() && z >= lo && z <= hi;
    let n_valid = depth.depth[..w * h].iter().filter(|&&z| ok(z)).count();
    if n_valid == 0 {
        return Vec::new();
    }
    let stride = ((n_valid as f64 / cfg.max_points as f64).sqrt().round() as usize).max(1);
    let off = stride / 2;
    let mut pts = Vec::with_capacity(cfg.max_points + cfg.max_points / 2);
    for v in (off..h).step_by(stride) {
        let row = &depth.depth[v * w..(v + 1) * w];
        for u in (off..w).step_by(stride) {
            let z = row[u];
            if ok(z) {
                let z = z as f64;
                let pc = Point3::new(
                    (u as f64 - intr.cx) / intr.fx * z,
                    (v as f64 - intr.cy) / intr.fy * z,
                    z,
                );
                pts.push(body_cam * pc);
            }
        }
    }
    pts
}

/// Register a depth frame against `sdf`, starting from `initial` (`T_world_body`, typically the
/// filter's prediction). `body_cam` is the camera extrinsic `T_body_cam`.
pub fn register(
    depth: &DepthImage,
    sdf: &dyn SignedDistanceField,
    initial: &Isometry3<f64>,
    body_cam: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> RegistrationResult {
    let pts = extract_points(depth, body_cam, cfg);
    register_points(&pts, &body_cam.translation.vector.into(), sdf, initial, cfg)
}

#[derive(Debug, Clone, Copy)]
struct Accum {
    h: Matrix6<f64>,
    g: Vector6<f64>,
    cost: f64,
    valid: usize,
    inliers: usize,
    structure: usize,
    structure_inliers: usize,
    sum_sq_inliers: f64,
    sum_w: f64,
    sum_wr2: f64,
    sum_lever2: f64,
    used: usize,
}

fn evaluate(
    pts: &[Point3<f64>],
    cam_body: &Point3<f64>,
    sdf: &dyn SignedDistanceField,
    pose: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> Accum {
    let r = pose.rotation.to_rotation_matrix();
    let rt = r.transpose();
    let t = pose.translation.vector;
    let gate_cost = cfg.loss.cost(cfg.max_residual);
    let mut a = Accum {
        h: Matrix6::zeros(),
        g: Vector6::zeros(),
        cost: 0.0,
        valid: 0,
        inliers: 0,
        structure: 0,
        structure_inliers: 0,
        sum_sq_inliers: 0.0,
        sum_w: 0.0,
        sum_wr2: 0.0,
        sum_lever2: 0.0,
        used: 0,
    };
    // Upper triangle accumulated by hand (21 entries) for speed; mirrored at the end.
    let mut hu = [0.0f64; 21];
    let noise_gain = cfg.depth_sigma_at_1m;
    for p in pts {
        let pw = Point3::from(r * p.coords + t);
        let Some((d, grad)) = sdf.distance_and_gradient(&pw) else {
            a.cost += gate_cost;
            continue;
        };
        if !d.is_finite() || !grad.iter().all(|x| x.is_finite()) {
            a.cost += gate_cost;
            continue;
        }
        a.valid += 1;
        let ad = d.abs();
        let is_structure = grad.z.abs() < cfg.structure_max_nz * grad.norm();
        a.structure += is_structure as usize;
        if ad <= cfg.inlier_threshold + noise_gain * p.coords.norm_squared() {
            a.inliers += 1;
            a.structure_inliers += is_structure as usize;
            a.sum_sq_inliers += d * d;
        }
        let n = rt * grad;
        // Facing test in the body frame: the ray from the point back to the camera.
        let back = cam_body.coords - p.coords;
        let facing = n.dot(&back) >= cfg.min_facing_cosine * n.norm() * back.norm();
        if ad > cfg.max_residual || !facing {
            a.cost += gate_cost;
            continue;
        }
        let w = cfg.loss.weight(d);
        a.cost += cfg.loss.cost(d);
        let c = p.coords.cross(&n);
        let j = [n.x, n.y, n.z, c.x, c.y, c.z];
        let mut k = 0;
        for i in 0..6 {
            let wji = w * j[i];
            a.g[i] += wji * d;
            for jj in j.iter().skip(i) {
                hu[k] += wji * jj;
                k += 1;
            }
        }
        a.sum_w += w;
        a.sum_wr2 += w * d * d;
        a.sum_lever2 += p.coords.norm_squared();
        a.used += 1;
    }
    let mut k = 0;
    for i in 0..6 {
        for jj in i..6 {
            a.h[(i, jj)] = hu[k];
            a.h[(jj, i)] = hu[k];
            k += 1;
        }
    }
    a
}

/// The range scaling of the Hessian: rotation rows/columns divided by the points' RMS lever arm,
/// so that eigenvalues compare metres with metres.
fn range_scale(acc: &Accum) -> Matrix6<f64> {
    let lever = (acc.sum_lever2 / acc.used.max(1) as f64).sqrt().max(0.1);
    let mut d = Vector6::repeat(1.0);
    for i in 3..6 {
        d[i] = 1.0 / lever;
    }
    Matrix6::from_diagonal(&d)
}

/// The unobserved directions of a frame (range-scaled coordinates of right increments).
#[derive(Debug, Clone, Copy)]
struct WeakDirections {
    /// Range scaling `D` (scaled Hessian `D H D`).
    scale: Matrix6<f64>,
    /// Eigenvalues of the full scaled Hessian (condition number, smallest eigenvalue).
    values: Vector6<f64>,
    /// Eigen-decomposition of the scaled Hessian compressed to the observed subspace
    /// (`P D H D P`, `P` the projector that removes the unobserved directions).
    vectors: Matrix6<f64>,
    compressed: Vector6<f64>,
    /// Which compressed eigen-directions are unobserved.
    weak: [bool; 6],
    /// Orthonormal basis of the unobserved directions (first `count` columns).
    basis: Matrix6<f64>,
    count: usize,
}

impl WeakDirections {
    fn of(acc: &Accum, cfg: &RegistrationConfig) -> Self {
        let scale = range_scale(acc);
        let hs = scale * acc.h * scale;
        let e = SymmetricEigen::new(hs);
        let max = e.eigenvalues.max().max(0.0);
        let mut basis = Matrix6::zeros();
        let mut count = 0;
        let add = |u: Vector6<f64>, basis: &mut Matrix6<f64>, count: &mut usize| {
            let mut u = u;
            for k in 0..*count {
                let b = basis.column(k).into_owned();
                u -= b * b.dot(&u);
            }
            let n = u.norm();
            if n > 1e-6 && *count < 6 {
                basis.set_column(*count, &(u / n));
                *count += 1;
            }
        };
        if cfg.degenerate_condition.is_finite() && max > 0.0 {
            for i in 0..6 {
                if e.eigenvalues[i] < max / cfg.degenerate_condition.max(1.0) {
                    add(
                        e.eigenvectors.column(i).into_owned(),
                        &mut basis,
                        &mut count,
                    );
                }
            }
        }
        let (vectors, compressed, weak) = if count == 0 {
            (e.eigenvectors, e.eigenvalues, [false; 6])
        } else {
            let u = basis.columns(0, count);
            let p = Matrix6::identity() - u * u.transpose();
            let c = SymmetricEigen::new(p * hs * p);
            let mut weak = [false; 6];
            for (i, w) in weak.iter_mut().enumerate() {
                *w = (u.transpose() * c.eigenvectors.column(i)).norm_squared() > 0.5;
            }
            (c.eigenvectors, c.eigenvalues, weak)
        };
        Self {
            scale,
            values: e.eigenvalues,
            vectors,
            compressed,
            weak,
            basis,
            count,
        }
    }

    /// Remove the unobserved components of a step (right increment `(rho, phi)`).
    fn project(&self, step: &Vector6<f64>) -> Vector6<f64> {
        if self.count == 0 {
            return *step;
        }
        // Scaled coordinates: s = D^-1 step.
        let inv = Matrix6::from_diagonal(&self.scale.diagonal().map(|x| 1.0 / x));
        let mut s = inv * step;
        for k in 0..self.count {
            let b = self.basis.column(k);
            s -= b * b.dot(&s);
        }
        self.scale * s
    }
}

/// The robust cost the registration minimises, at `pose` (for scoring and diagnostics).
pub fn robust_cost(
    pts: &[Point3<f64>],
    cam_body: &Point3<f64>,
    sdf: &dyn SignedDistanceField,
    pose: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> f64 {
    evaluate(pts, cam_body, sdf, pose, cfg).cost
}

/// Register body-frame points (from [`extract_points`]) against `sdf`, starting from `initial`.
/// `cam_body` is the camera centre in the body frame (the translation of `T_body_cam`), used to
/// refuse associations with back faces.
pub fn register_points(
    pts: &[Point3<f64>],
    cam_body: &Point3<f64>,
    sdf: &dyn SignedDistanceField,
    initial: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> RegistrationResult {
    let mut pose = *initial;
    let mut acc = evaluate(pts, cam_body, sdf, &pose, cfg);
    let mut lambda = cfg.lm_lambda;
    let mut iterations = 0;
    let mut converged = false;
    if acc.valid >= 6 && acc.valid >= cfg.min_valid_points.min(pts.len()).max(6) {
        for _ in 0..cfg.max_iterations {
            iterations += 1;
            let diag = Matrix6::from_diagonal(&acc.h.diagonal());
            let scale = acc.h.trace().max(1e-12) * 1e-9;
            let damped = acc.h + lambda * diag + Matrix6::identity() * scale;
            let Some(ch) = damped.cholesky() else { break };
            let step = -ch.solve(&acc.g);
            if !step.iter().all(|x| x.is_finite()) {
                break;
            }
            let step = WeakDirections::of(&acc, cfg).project(&step);
            let cand = boxplus(&pose, &step);
            let cand_acc = evaluate(pts, cam_body, sdf, &cand, cfg);
            if !cfg.lm_accept_test || cand_acc.cost <= acc.cost {
                pose = cand;
                acc = cand_acc;
                // A heavily damped step is small without being at a minimum: judge convergence
                // on the (approximately) undamped step.
                let undamped = step.norm() * (1.0 + lambda);
                lambda = (lambda / 3.0).max(1e-9);
                if undamped < cfg.convergence_step {
                    converged = true;
                    break;
                }
            } else {
                lambda *= 5.0;
                if lambda > 1e3 {
                    // No descent left: we are at a minimum of the robust cost.
                    converged = step.norm() < 10.0 * cfg.convergence_step;
                    break;
                }
            }
        }
    }
    finish(pts.len(), pose, initial, &acc, iterations, converged, cfg)
}

fn finish(
    n_points: usize,
    pose: Isometry3<f64>,
    initial: &Isometry3<f64>,
    acc: &Accum,
    iterations: usize,
    converged: bool,
    cfg: &RegistrationConfig,
) -> RegistrationResult {
    let inlier_ratio = if acc.valid > 0 {
        acc.inliers as f64 / acc.valid as f64
    } else {
        0.0
    };
    let structure_inlier_ratio = if acc.structure > 0 {
        acc.structure_inliers as f64 / acc.structure as f64
    } else {
        0.0
    };
    let rms = if acc.inliers > 0 {
        (acc.sum_sq_inliers / acc.inliers as f64).sqrt()
    } else {
        f64::INFINITY
    };
    // Range-scaled Hessian: rotation rows/columns divided by the points' RMS lever arm, so the
    // condition number compares metres with metres.
    let weak = WeakDirections::of(acc, cfg);
    let (cond, min_eig) = {
        let max = weak.values.max();
        let min = weak.values.min();
        let cond = if min > max * 1e-15 && min > 0.0 {
            max / min
        } else {
            f64::INFINITY
        };
        (cond, min.max(0.0) / acc.valid.max(1) as f64)
    };
    let finite = pose.translation.vector.iter().all(|x| x.is_finite())
        && pose.rotation.coords.iter().all(|x| x.is_finite());
    let verdict = if !finite {
        FitnessVerdict::Diverged
    } else if acc.valid < cfg.min_valid_points.max(6) {
        FitnessVerdict::TooFewPoints
    } else if inlier_ratio < cfg.min_inlier_ratio
        || (acc.structure >= cfg.min_structure_points
            && structure_inlier_ratio < cfg.min_structure_inlier_ratio)
    {
        FitnessVerdict::LowInlierRatio
    } else if rms > cfg.max_rms {
        FitnessVerdict::HighResidual
    } else if cond.is_nan() || cond > cfg.max_condition || acc.structure < cfg.min_structure_points
    {
        FitnessVerdict::Degenerate
    } else {
        FitnessVerdict::Trusted
    };
    let trusted = verdict == FitnessVerdict::Trusted;
    let pose = if finite { pose } else { *initial };
    let covariance = if trusted {
        covariance_from(acc, &weak, &pose, cfg)
    } else {
        Matrix6::identity() * 1e6
    };
    RegistrationResult {
        pose,
        fitness: Fitness {
            points: n_points,
            valid_points: acc.valid,
            inliers: acc.inliers,
            inlier_ratio,
            structure_points: acc.structure,
            structure_inlier_ratio,
            rms_residual: rms,
            condition_number: cond,
            min_eigenvalue: min_eig,
            unobserved_directions: weak.count,
            iterations,
            converged,
            verdict,
            trusted,
        },
        covariance,
        information: acc.h,
    }
}

/// Variance (scaled units: m^2, rad^2 m^2) given to an unobserved direction: no information.
const UNOBSERVED_VARIANCE: f64 = 1e4;

fn covariance_from(
    acc: &Accum,
    weak: &WeakDirections,
    pose: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> Matrix6<f64> {
    let dof = (acc.sum_w - 6.0).max(1.0);
    let sigma2 =
        (acc.sum_wr2 / dof).max(cfg.point_sigma * cfg.point_sigma) * cfg.covariance_inflation;
    // Inverse of the scaled Hessian D H D, then H^-1 = D (D H D)^-1 D.
    let max = weak.compressed.max().max(1e-12);
    let inv = Vector6::from_fn(|i, _| {
        if weak.weak[i] {
            UNOBSERVED_VARIANCE
        } else {
            sigma2 / weak.compressed[i].max(max * 1e-9)
        }
    });
    let cov_scaled = weak.vectors * Matrix6::from_diagonal(&inv) * weak.vectors.transpose();
    let cov_rho = weak.scale * cov_scaled * weak.scale;
    // Right increment (rho, phi) -> [dp world, dtheta body]: dp = R rho (first order).
    let r: Matrix3<f64> = pose.rotation.to_rotation_matrix().into_inner();
    let mut a = Matrix6::identity();
    a.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    let mut cov = a * cov_rho * a.transpose();
    for i in 0..3 {
        cov[(i, i)] += cfg.min_translation_std * cfg.min_translation_std;
        cov[(i + 3, i + 3)] += cfg.min_rotation_std * cfg.min_rotation_std;
    }
    0.5 * (cov + cov.transpose())
}
