//! Branch-free f32 math that the compiler can vectorise inside SoA loops, and a lane-parallel
//! Gaussian noise generator (xoshiro128++ lanes seeded from ChaCha8, Box-Muller).

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FRAC_2_PI: f32 = std::f32::consts::FRAC_2_PI;
// pi/2 split for Cody-Waite reduction.
const PIO2_HI: f32 = 1.570_796_4;
const PIO2_LO: f32 = -4.371_139e-8;

/// (sin x, cos x), absolute error below 2e-6 for |x| < 30 (1e-5 for |x| < 150).
#[inline(always)]
pub fn sin_cos(x: f32) -> (f32, f32) {
    let q = (x * FRAC_2_PI).round();
    let r = (x - q * PIO2_HI) - q * PIO2_LO;
    let r2 = r * r;
    let s = r + r
        * r2
        * (-1.666_666_7e-1 + r2 * (8.333_333e-3 + r2 * (-1.984_127e-4 + r2 * 2.755_731_4e-6)));
    let c = 1.0 + r2 * (-0.5 + r2 * (4.166_666_8e-2 + r2 * (-1.388_889e-3 + r2 * 2.480_158_7e-5)));
    // Integer quadrant without a saturating float->int conversion (which does not vectorise):
    // adding 1.5 * 2^23 leaves q in the low mantissa bits (|q| < 2^22), two's-complement mod 4.
    let qi = (q + 12_582_912.0).to_bits();
    let swap = (qi & 1) != 0;
    let (s1, c1) = if swap { (c, s) } else { (s, c) };
    let sin = if (qi & 2) != 0 { -s1 } else { s1 };
    let cos = if (qi.wrapping_add(1) & 2) != 0 {
        -c1
    } else {
        c1
    };
    (sin, cos)
}

/// atan2(y, x), absolute error about 1e-6 rad.
#[inline(always)]
pub fn atan2(y: f32, x: f32) -> f32 {
    let ax = x.abs();
    let ay = y.abs();
    let mx = ax.max(ay);
    let mn = ax.min(ay);
    let a = if mx > 0.0 { mn / mx } else { 0.0 };
    // atan on [0, 1], Abramowitz & Stegun 4.4.49 (error < 1e-7 in exact arithmetic).
    let s = a * a;
    let r = a
        * (0.999_999_3
            + s * (-0.333_298_57
                + s * (0.199_465_36
                    + s * (-0.139_085_34
                        + s * (0.096_420_04
                            + s * (-0.055_909_886 + s * (0.021_861_23 - s * 0.004_054_058)))))));
    let r = if ay > ax {
        std::f32::consts::FRAC_PI_2 - r
    } else {
        r
    };
    let r = if x < 0.0 { std::f32::consts::PI - r } else { r };
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// Wraps an angle to [-pi, pi].
#[inline(always)]
pub fn wrap(a: f32) -> f32 {
    a - (a * (1.0 / std::f32::consts::TAU)).round() * std::f32::consts::TAU
}

/// Natural log for x in (0, inf), relative error about 1e-7 (normal floats only).
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000); // [1, 2)
    let s = (m - 1.0) / (m + 1.0); // [0, 1/3)
    let s2 = s * s;
    let p = 2.0
        * s
        * (1.0
            + s2 * (1.0 / 3.0
                + s2 * (0.2 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0 + s2 * (1.0 / 11.0))))));
    e as f32 * std::f32::consts::LN_2 + p
}

/// Number of parallel xoshiro128++ lanes.
pub const LANES: usize = 64;

/// Lane-parallel standard normal generator. Deterministic for its seed.
#[derive(Debug, Clone)]
pub struct NormalGen {
    s: [[u32; LANES]; 4],
    a: [u32; LANES],
    b: [u32; LANES],
}

impl NormalGen {
    /// Seeds every lane from a ChaCha8 stream.
    pub fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut s = [[0u32; LANES]; 4];
        for lane in 0..LANES {
            loop {
                for w in s.iter_mut() {
                    w[lane] = rng.next_u32();
                }
                if s.iter().any(|w| w[lane] != 0) {
                    break;
                }
            }
        }
        Self {
            s,
            a: [0; LANES],
            b: [0; LANES],
        }
    }

    #[inline(always)]
    fn next_pair(&mut self) {
        let [s0, s1, s2, s3] = &mut self.s;
        for l in 0..LANES {
            // xoshiro128++, twice: two outputs per lane.
            let r = s0[l].wrapping_add(s3[l]).rotate_left(7).wrapping_add(s0[l]);
            let t = s1[l] << 9;
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t;
            s3[l] = s3[l].rotate_left(11);
            self.a[l] = r;
            let r = s0[l].wrapping_add(s3[l]).rotate_left(7).wrapping_add(s0[l]);
            let t = s1[l] << 9;
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t;
            s3[l] = s3[l].rotate_left(11);
            self.b[l] = r;
        }
    }

    /// Fills `out` with N(0, std^2) samples.
    pub fn fill(&mut self, out: &mut [f32], std: f32) {
        const SCALE: f32 = 1.0 / 16_777_216.0;
        let mut chunks = out.chunks_exact_mut(2 * LANES);
        for chunk in &mut chunks {
            self.next_pair();
            let (lo, hi) = chunk.split_at_mut(LANES);
            for l in 0..LANES {
                let u1 = ((self.a[l] >> 8) as f32 + 1.0) * SCALE; // (0, 1]
                let u2 = (self.b[l] >> 8) as f32 * SCALE; // [0, 1)
                let r = std * (-2.0 * ln(u1)).sqrt();
                let (s, c) = sin_cos(std::f32::consts::TAU * u2);
                lo[l] = r * c;
                hi[l] = r * s;
            }
        }
        let rest = chunks.into_remainder();
        if !rest.is_empty() {
            let mut tmp = [0.0f32; 2 * LANES];
            self.fill(&mut tmp, std);
            let n = rest.len();
            rest.copy_from_slice(&tmp[..n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_atan2_ln_are_accurate() {
        let mut worst = 0.0f32;
        let mut worst_far = 0.0f32;
        for i in -20000..20000 {
            let x = i as f32 * 0.00731;
            let (s, c) = sin_cos(x);
            let e = (s - x.sin()).abs().max((c - x.cos()).abs());
            if x.abs() < 30.0 {
                worst = worst.max(e);
            } else {
                worst_far = worst_far.max(e);
            }
        }
        assert!(worst < 2e-6, "sin_cos error {worst}");
        assert!(worst_far < 1e-5, "sin_cos error far {worst_far}");
        let mut worst = 0.0f32;
        for i in 0..400 {
            let a = i as f32 * 0.0157;
            for r in [0.3f32, 2.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                for (yy, xx) in [(y, x), (-y, x), (y, -x), (-y, -x)] {
                    worst = worst.max(wrap(atan2(yy, xx) - yy.atan2(xx)).abs());
                }
            }
        }
        assert!(worst < 2e-5, "atan2 error {worst}");
        let mut worst = 0.0f32;
        for i in 1..10000 {
            let x = i as f32 * 1e-4;
            worst = worst.max((ln(x) - x.ln()).abs());
        }
        assert!(worst < 2e-6, "ln error {worst}");
        assert!((wrap(2.5 * std::f32::consts::PI) - std::f32::consts::FRAC_PI_2).abs() < 1e-5);
        assert!((wrap(-7.0) - (-7.0 + std::f32::consts::TAU)).abs() < 1e-5);
    }

    #[test]
    fn normals_have_unit_moments_and_are_deterministic() {
        let mut g = NormalGen::new(7);
        let mut v = vec![0.0f32; 200_001];
        g.fill(&mut v, 0.5);
        let n = v.len() as f64;
        let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = v
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(2))
            .sum::<f64>()
            / n;
        let kurt = v
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(4))
            .sum::<f64>()
            / n
            / (var * var);
        assert!(mean.abs() < 0.005, "mean {mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.005, "std {}", var.sqrt());
        assert!((kurt - 3.0).abs() < 0.05, "kurtosis {kurt}");
        let mut g2 = NormalGen::new(7);
        let mut w = vec![0.0f32; 200_001];
        g2.fill(&mut w, 0.5);
        assert_eq!(v, w);
    }
}
