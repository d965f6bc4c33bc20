//! The ballistic task (spec section 1): a ball thrown once, with the launch angle and the
//! force as the two genes.

use serde::{Deserialize, Serialize};

use super::{Budget, Evaluation, GroundTruth, Layout, SensoryShape, Task};

/// Gravitational acceleration (m/s²).
pub const GRAVITY: f64 = 9.81;
/// Force of a gene equal to 1 (N); the ball's mass is 1 and the time step 1 s.
pub const MAX_FORCE: f64 = 200.0;
/// Coefficient of restitution of a bounce.
pub const RESTITUTION: f64 = 0.6;
/// Number of recorded positions, the launch point included.
pub const STEPS: usize = super::STEPS;

/// Which descriptor the `genotype` variant reads off a ballistic genotype.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum GenotypeDescriptor {
    /// The raw genes (the thesis code).
    Raw,
    /// The mapped genes rescaled to [-1, 1], `2p − 1` (Cully's code).
    Phenotype,
}

/// What becomes of a dead throw (spec sections 1 and 15).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum DeadThrows {
    /// Dead controllers are not evaluated and never enter an archive (the spec).
    #[default]
    Excluded,
    /// The thesis code's: evaluated like any throw, with 100 zeros of sensory data (the
    /// first 50 recorded points the code's encoder reads are zeros) and the analytic ground
    /// truth, so they are described, inserted and selected like live ones.
    Kept,
}

/// The ballistic task with its gene mapping `p = offset + scale·g`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ballistic {
    pub gene_min: f64,
    pub gene_max: f64,
    pub gene_offset: f64,
    pub gene_scale: f64,
    pub genotype_descriptor: GenotypeDescriptor,
    /// Absent in earlier files: excluded.
    #[serde(default)]
    pub dead_throws: DeadThrows,
}

impl Ballistic {
    /// The thesis's genes: in [0.001, 0.999], p = g, raw genes as the genotype descriptor.
    pub fn thesis() -> Self {
        Self {
            gene_min: 0.001,
            gene_max: 0.999,
            gene_offset: 0.0,
            gene_scale: 1.0,
            genotype_descriptor: GenotypeDescriptor::Raw,
            dead_throws: DeadThrows::Excluded,
        }
    }

    /// Cully's genes: in [0, 1], p = 0.1 + 0.8·g, 2p − 1 as the genotype descriptor.
    pub fn cully2019() -> Self {
        Self {
            gene_min: 0.0,
            gene_max: 1.0,
            gene_offset: 0.1,
            gene_scale: 0.8,
            genotype_descriptor: GenotypeDescriptor::Phenotype,
            dead_throws: DeadThrows::Excluded,
        }
    }
}

/// The two physical parameters of a throw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Throw {
    /// Launch angle (rad), in [0, π/2].
    pub angle: f64,
    /// Launch force (N), in [0, 200].
    pub force: f64,
}

impl Throw {
    /// The ball never leaves the ground when the vertical impulse cannot beat three steps of
    /// gravity (spec section 1).
    pub fn is_dead(&self) -> bool {
        self.force * self.angle.sin() <= 3.0 * GRAVITY
    }

    /// The 50 recorded positions, launch point first (spec section 1, step for step).
    pub fn trajectory(&self) -> [[f64; 2]; STEPS] {
        let (s, c) = self.angle.sin_cos();
        // The launch force acts for the first step only.
        let mut a = [self.force * c, self.force * s - GRAVITY];
        let mut v = [0.0, 0.0];
        let mut p = [0.0, 0.0];
        let mut out = [[0.0; 2]; STEPS];
        for point in out.iter_mut().skip(1) {
            v[0] += a[0];
            v[1] += a[1];
            p[0] += v[0];
            p[1] += v[1];
            a = [0.0, -GRAVITY];
            if p[1] <= 0.0 {
                // Bounce: the rebound speed replaces gravity for the next step.
                p[1] = 0.0;
                a[1] = -RESTITUTION * v[1];
                v[1] = 0.0;
            }
            *point = p;
        }
        out
    }

    /// x at the apex and the apex height, analytically, mapped to [-1, 1] by `v/1000 − 1`
    /// (the codes' `v/2000·2 − 1`; the thesis text's "/4000" is not what was run).
    pub fn ground_truth(&self) -> [f64; 2] {
        let (s, c) = self.angle.sin_cos();
        let vx = self.force * c;
        let vy = self.force * s - GRAVITY;
        let (px, py) = (vx / 2.0, vy / 2.0);
        let tmax = self.force * s / GRAVITY - 1.0;
        [
            (vx * tmax + px) / 1000.0 - 1.0,
            (-GRAVITY * 0.5 * tmax * tmax + vy * tmax + py) / 1000.0 - 1.0,
        ]
    }
}

/// The largest launch force [`Ballistic::validate`] accepts (N): every value a throw
/// computes is bounded by a few thousand times its square, so nothing overflows below it.
pub const MAX_VALID_FORCE: f64 = 1e100;

impl Ballistic {
    /// Refuses a gene range whose width is not finite, or whose throws at its ends leave
    /// the floating-point numbers: a phenotype `p = offset + scale·g` that is not finite, or
    /// a launch force beyond [`MAX_VALID_FORCE`] (the angle's sine and cosine are bounded,
    /// and the force is largest at an end of the range).
    pub fn validate(&self) -> Result<(), String> {
        let (lo, hi) = (self.gene_min, self.gene_max);
        let show = crate::files::format_f64;
        if !(hi - lo).is_finite() {
            return Err(format!(
                "ballistic.gene_max − ballistic.gene_min is not a finite number (got [{}, {}]); narrow the range",
                show(lo),
                show(hi)
            ));
        }
        for g in [lo, hi] {
            let p = self.gene_offset + self.gene_scale * g;
            let force = (p * MAX_FORCE).abs();
            if force.is_nan() || force > MAX_VALID_FORCE {
                return Err(format!(
                    "ballistic: the gene {} maps to p = gene_offset + gene_scale·g = {}, a launch force of {} N beyond the {} N any throw can be computed with; narrow [gene_min, gene_max] or lower gene_scale and gene_offset",
                    show(g),
                    show(p),
                    show(force),
                    show(MAX_VALID_FORCE)
                ));
            }
        }
        Ok(())
    }

    /// The throw a genotype encodes.
    pub fn throw(&self, genes: &[f64]) -> Throw {
        let p0 = self.gene_offset + self.gene_scale * genes[0];
        let p1 = self.gene_offset + self.gene_scale * genes[1];
        Throw {
            angle: p0 * std::f64::consts::FRAC_PI_2,
            force: p1 * MAX_FORCE,
        }
    }
}

impl Task for Ballistic {
    fn genotype_len(&self) -> usize {
        2
    }

    fn gene_bounds(&self) -> (f64, f64) {
        (self.gene_min, self.gene_max)
    }

    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
        let throw = self.throw(genes);
        if throw.is_dead() {
            return (self.dead_throws == DeadThrows::Kept)
                .then(|| Evaluation::new(vec![0.0; 2 * STEPS], throw.ground_truth()));
        }
        let trajectory = throw.trajectory();
        // Block-wise: all x's, then all y's.
        let sensory = (0..2)
            .flat_map(|axis| trajectory.iter().map(move |p| p[axis]))
            .collect();
        Some(Evaluation::new(sensory, throw.ground_truth()))
    }

    fn genotype_descriptor(&self, genes: &[f64]) -> Vec<f64> {
        match self.genotype_descriptor {
            GenotypeDescriptor::Raw => genes.to_vec(),
            GenotypeDescriptor::Phenotype => genes
                .iter()
                .map(|g| 2.0 * (self.gene_offset + self.gene_scale * g) - 1.0)
                .collect(),
        }
    }

    /// The full 2-D grid of `size` × `size` genotypes (the seed is not needed).
    fn design(&self, size: usize, _seed: u64) -> Vec<Vec<f64>> {
        super::genotype_grid_2d(self.gene_bounds(), size)
    }

    fn design_len(&self, size: usize) -> usize {
        size.saturating_mul(size)
    }

    /// 50 recorded positions, all x's, then all y's.
    fn sensory_shape(&self) -> SensoryShape {
        SensoryShape::points(Layout::Blocks)
    }

    /// The x position at the apex and the apex height, in [-1, 1]² (spec section 1); the
    /// scatters' limits are the thesis figures'.
    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth {
            // The spec's labels, with the scale said (ours: the spec leaves it unsaid).
            labels: [
                "X position at max height (normalised, [-1, 1])".into(),
                "Max height achieved (normalised, [-1, 1])".into(),
            ],
            bounds: [(-1.0, 1.0); 2],
            view: [(-1.25, 1.15), (-1.15, 1.0)],
        })
    }

    /// The thesis's budget, 5000 generations of 200, a 100×100 pretraining grid and a
    /// 300×300 reference grid.
    fn budget(&self) -> Budget {
        Budget {
            generations: 5000,
            offspring: 200,
            pretrain_design: 100,
            reference_design: 300,
        }
    }

    fn key(&self) -> String {
        let dead = match self.dead_throws {
            DeadThrows::Excluded => "",
            DeadThrows::Kept => "-dead",
        };
        format!(
            "ballistic-g{}_{}-p{}_{}{dead}",
            self.gene_min, self.gene_max, self.gene_offset, self.gene_scale
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn thesis() -> Ballistic {
        Ballistic::thesis()
    }

    #[test]
    fn vertical_throw_bounces_as_the_spec_steps_it() {
        // θ = π/2, F = 40: a = (≈0, 30.19); worked by hand from the spec's loop.
        let throw = Throw {
            angle: std::f64::consts::FRAC_PI_2,
            force: 40.0,
        };
        let y: Vec<f64> = throw.trajectory().iter().map(|p| p[1]).collect();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert_eq!(y[0], 0.0);
        // v: 30.19, 20.38, 10.57, 0.76, -9.05, -18.86 ; p: cumulative sums.
        assert!(close(y[1], 30.19));
        assert!(close(y[2], 50.57));
        assert!(close(y[3], 61.14));
        assert!(close(y[4], 61.90));
        assert!(close(y[5], 52.85));
        assert!(close(y[6], 33.99));
        // v = -28.67 takes p to 5.32, then v = -38.48 takes it below 0: impact at step 8.
        assert!(close(y[7], 5.32));
        assert_eq!(y[8], 0.0);
        // Next step: no gravity, v.y = 0.6·38.48 = 23.088.
        assert!(close(y[9], 23.088));
        // Then gravity again: v = 13.278, p = 36.366.
        assert!(close(y[10], 36.366));
        // x stays at F·cos(π/2) summed, i.e. ~1e-15 per step.
        assert!(throw.trajectory().iter().all(|p| p[0].abs() < 1e-12));
    }

    #[test]
    fn ground_truth_of_a_45_degree_throw() {
        // θ = π/4, F = 100: Vx = 70.7107, Vy = 60.9007, tmax = 6.20803.
        let throw = Throw {
            angle: std::f64::consts::FRAC_PI_4,
            force: 100.0,
        };
        let [x, y] = throw.ground_truth();
        let vx = 100.0 / 2f64.sqrt();
        let vy = vx - 9.81;
        let t = vx / 9.81 - 1.0;
        let expect_x = (vx * t + vx / 2.0) / 1000.0 - 1.0;
        let expect_y = (-4.905 * t * t + vy * t + vy / 2.0) / 1000.0 - 1.0;
        assert!(
            (x - expect_x).abs() < 1e-12 && (x - -0.525_671).abs() < 1e-5,
            "{x}"
        );
        assert!(
            (y - expect_y).abs() < 1e-12 && (y - -0.780_513).abs() < 1e-5,
            "{y}"
        );
    }

    #[test]
    fn dead_throw_cut_is_three_steps_of_gravity() {
        let task = thesis();
        // θ = π/2 exactly at g0 = 1 is outside the thesis range; use the mapping directly.
        let at = |force: f64| Throw {
            angle: std::f64::consts::FRAC_PI_2,
            force,
        };
        assert!(at(3.0 * GRAVITY).is_dead());
        assert!(!at(3.0 * GRAVITY + 1e-9).is_dead());
        // g = (0.999, 0.1): F sinθ = 20 · 0.99999 < 29.43, dead; (0.999, 0.2): 40 > 29.43.
        assert!(task.evaluate(&[0.999, 0.1]).is_none());
        assert!(task.evaluate(&[0.999, 0.2]).is_some());
        // A flat throw is dead whatever its force.
        assert!(task.evaluate(&[0.001, 0.999]).is_none());
    }

    #[test]
    fn sensory_data_is_block_wise() {
        let task = thesis();
        let e = task.evaluate(&[0.5, 0.5]).unwrap();
        let traj = task.throw(&[0.5, 0.5]).trajectory();
        assert_eq!(e.sensory.len(), 100);
        for (i, p) in traj.iter().enumerate() {
            assert_eq!(e.sensory[i], p[0]);
            assert_eq!(e.sensory[50 + i], p[1]);
        }
    }

    #[test]
    fn cully_mapping_and_genotype_descriptor() {
        let task = Ballistic::cully2019();
        let throw = task.throw(&[0.0, 1.0]);
        assert!((throw.angle - 0.1 * std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((throw.force - 180.0).abs() < 1e-12);
        let d = task.genotype_descriptor(&[0.0, 1.0]);
        assert!((d[0] - -0.8).abs() < 1e-15 && (d[1] - 0.8).abs() < 1e-15);
        assert_eq!(
            thesis().genotype_descriptor(&[0.25, 0.75]),
            vec![0.25, 0.75]
        );
    }
}
