//! Left-right symmetry for data augmentation (as rsl_rl's `symmetry_cfg` with
//! `use_data_augmentation`): a task whose robot and terrain distribution are mirror-symmetric gives
//! the mirror image of its observations and actions as signed permutations, and PPO trains on every
//! minibatch twice, as sampled and mirrored. The mirrored half reuses the sample's advantage, return
//! and old log-probability (rsl_rl does the same); KL for the adaptive learning rate is taken over the
//! sampled half only.
//!
//! Use it from the start of a run: the mirrored half teaches only while the policy is near-symmetric.
//! Switched on at iteration 6575 of the recovery run (a policy grown asymmetric), the update ran ~5x
//! slower than without (1.9 s vs 0.35 s): mirrored actions so improbable under the policy that their
//! ratios underflowed, feeding subnormal gradients to the gemm backward (now flushed to 0), and such
//! samples carry no gradient anyway. On random data the cost is what the doubled batch predicts
//! (`cargo run --release -p quadwheel-rl --example sym_speed`: 0.38 s -> 0.84 s per update at the
//! recovery task's size, 2 threads).

use crate::RlError;

/// `out[i] = sign[i] * in[index[i]]` on each row of width `index.len()`.
#[derive(Debug, Clone, PartialEq)]
pub struct SignedPermutation {
    /// Source index of each output value.
    pub index: Vec<usize>,
    /// Sign of each output value (+1 or -1).
    pub sign: Vec<f32>,
}

impl SignedPermutation {
    /// The identity on `dim` values.
    pub fn identity(dim: usize) -> Self {
        Self {
            index: (0..dim).collect(),
            sign: vec![1.0; dim],
        }
    }

    /// Row width.
    pub fn dim(&self) -> usize {
        self.index.len()
    }

    /// Checks that this is a permutation with unit signs whose square is the identity (a mirror
    /// applied twice gives the row back).
    pub fn validate(&self, what: &str) -> Result<(), RlError> {
        let n = self.index.len();
        let bad = |m: String| Err(RlError::Config(format!("symmetry of {what}: {m}")));
        if self.sign.len() != n {
            return bad(format!("{} signs for {n} indices", self.sign.len()));
        }
        let mut seen = vec![false; n];
        for (i, &j) in self.index.iter().enumerate() {
            if j >= n || seen[j] {
                return bad(format!("index {j} at {i} is out of range or repeated"));
            }
            seen[j] = true;
            if self.sign[i].abs() != 1.0 {
                return bad(format!("sign {} at {i} is not +-1", self.sign[i]));
            }
            if self.index[j] != i || self.sign[i] * self.sign[j] != 1.0 {
                return bad(format!("not an involution at {i}"));
            }
        }
        Ok(())
    }

    /// Mirrors every row of `src` into `dst` (both `[rows x dim]`).
    pub fn apply_rows(&self, src: &[f32], dst: &mut [f32]) {
        let d = self.dim();
        for (o, i) in dst.chunks_exact_mut(d).zip(src.chunks_exact(d)) {
            for k in 0..d {
                o[k] = self.sign[k] * i[self.index[k]];
            }
        }
    }
}

/// The mirror maps of a task's actor observation, critic observation and action.
#[derive(Debug, Clone, PartialEq)]
pub struct Symmetry {
    pub obs: SignedPermutation,
    pub critic_obs: SignedPermutation,
    pub action: SignedPermutation,
}

impl Symmetry {
    /// Checks each map and its width against the learner's dims.
    pub fn validate(
        &self,
        obs_dim: usize,
        critic_obs_dim: usize,
        action_dim: usize,
    ) -> Result<(), RlError> {
        for (m, d, what) in [
            (&self.obs, obs_dim, "observations"),
            (&self.critic_obs, critic_obs_dim, "critic observations"),
            (&self.action, action_dim, "actions"),
        ] {
            if m.dim() != d {
                return Err(RlError::Config(format!(
                    "symmetry of {what}: width {}, the task has {d}",
                    m.dim()
                )));
            }
            m.validate(what)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mirror_is_checked_and_applied_per_row() {
        // swap 0 <-> 1, negate 2
        let m = SignedPermutation {
            index: vec![1, 0, 2],
            sign: vec![1.0, 1.0, -1.0],
        };
        m.validate("test").unwrap();
        let src = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut dst = [0.0; 6];
        m.apply_rows(&src, &mut dst);
        assert_eq!(dst, [2.0, 1.0, -3.0, 5.0, 4.0, -6.0]);
        let mut back = [0.0; 6];
        m.apply_rows(&dst, &mut back);
        assert_eq!(back, src);
        // a 3-cycle is a permutation but not a mirror
        let cycle = SignedPermutation {
            index: vec![1, 2, 0],
            sign: vec![1.0; 3],
        };
        assert!(cycle.validate("test").is_err());
        // swapped values must share the sign
        let odd = SignedPermutation {
            index: vec![1, 0],
            sign: vec![1.0, -1.0],
        };
        assert!(odd.validate("test").is_err());
        assert!(SignedPermutation::identity(4).validate("test").is_ok());
    }
}
