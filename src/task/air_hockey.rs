//! The air-hockey task (spec section 10, the original AURORA's second scenario): a planar
//! 4-joint arm on a table without gravity pushes a puck around a walled 2×2 room.
//!
//! The physics is [rapier2d](https://rapier.rs), a maintained rigid-body engine; nothing
//! here detects or resolves collisions by hand. An episode has two phases of 5 s each:
//!
//! 1. the arm alone (the puck's body is disabled, so nothing can touch it) is driven by its
//!    joint motors from the start pose (every joint at angle 0: the arm lies along +x) to
//!    the phase-1 targets, genes 0–3;
//! 2. the puck appears, at rest at (0.55, 0.5), and the motors drive the arm to the phase-2
//!    targets, genes 4–7. The puck's centre is recorded every 0.1 s, 50 times.
//!
//! Sensory data: the 100 recorded values interleaved `x0, y0, x1, y1, …` (spec section 10).
//! Ground truth: the puck's final position, already in the room's [-1, 1]². No controller
//! is dead.
//!
//! # Physical constants
//! The spec fixes the geometry (links 4 × 0.225, walls at ±1, puck radius 0.05 at
//! (0.55, 0.5), restitution 0.8, the phases and the recording). The rest are our choices:
//!
//! | constant | value | why |
//! |---|---|---|
//! | time step | 0.02 s (`air_hockey.time_step`) in phase 2 | 5 steps per record; with CCD on the puck and the links nothing tunnels through the 0.1-wide puck |
//! | phase-1 time step | 0.1 s (`air_hockey.phase1_time_step`) | the arm moves alone and touches nothing, so contacts need no fine step; the implicit motor springs are stable at it and settle to the same rest pose. 50 + 250 steps an episode instead of 500 make a 1000 × 128 run 1.6× faster |
//! | motor model | rapier's acceleration-based position motor | gains then do not depend on the links' masses |
//! | motor stiffness / damping | 20 s⁻² / 9 s⁻¹ (`motor_stiffness`, `motor_damping`) | critically damped (9 ≈ 2√20): a joint settles in about a second, so phase 1 always ends at rest at its targets, and a large target change still sweeps the arm fast enough to hit the puck hard |
//! | links | capsules of radius 0.02, density 1 | thin bars; the density only matters in contacts with the puck |
//! | arm self-collisions | none (collision groups) | the links of a planar arm move in stacked planes |
//! | puck | density 1, friction 0, linear damping 0.5 s⁻¹ | an air-hockey puck glides; a little drag lets it come to rest within an episode instead of bouncing for ever |
//! | walls | fixed, 0.1 thick, inner faces at ±1, restitution 0.8, friction 0 | the room of the spec; the puck's restitution is used for its wall bounces too |
//! | joint angles | relative to the previous link, unlimited | the genes are the motors' targets in [−π, π] |
//!
//! # Fitness
//! Minus the arm's energy (spec section 16): Σ over the physics steps of both phases and the
//! four joints of ω²·Δt, with ω a joint's angular velocity (its link's relative to the link
//! before) after the step, in rad²/s. The original AURORA sums the squared *commanded* servo
//! speeds 0.3·(θ* − θ) of its Box2D arm at 100 Hz; our joints follow rapier's motors, so the
//! motion itself is summed.
//!
//! Its bounds: f_max = 0, an arm that never moves (every target 0). f_min is derived from the
//! motor model. A joint driven from rest by the acceleration-based PD motor θ'' = k(θ* − θ) −
//! cθ' dissipates exactly its potential energy, d/dt(½θ'² + ½k(θ − θ*)²) = −cθ'², so a move
//! of Δ spends ∫θ'² dt = kΔ²/(2c) (at most kΔ²·T without damping, over a phase of T s).
//! rapier wraps a motor's angle error to (−π, π], so no joint moves more than π in a phase.
//! Four independent joints over two phases thus spend at most 8·k·min(1/(2c), 5 s)·π², 87.7
//! at the default gains, and f_min is twice that, −175.5, for the chain's coupling and the
//! puck's knocks ([`AirHockey::fitness_min`]). Measured: a single joint's π/2 move spends 2.56
//! against the identity's 2.74 (the integrator damps a little); 300 random genotypes and the
//! 16 largest moves (every joint by π in both phases) stay above f_min, the worst at 76.0. A
//! fitness below f_min would be clamped to it; none has been seen.
//!
//! rapier runs single-threaded inside an episode (its `parallel` feature is off), so an
//! episode is a pure function of the genes; episodes run in parallel across offspring.

use rapier2d::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Budget, Evaluation, FitnessBounds, GroundTruth, Layout, SensoryShape, Task};

/// Number of arm links (and joints).
pub const LINKS: usize = 4;
/// Length of each link.
pub const LINK_LENGTH: f64 = 0.225;
/// Radius of the links' capsules.
const LINK_RADIUS: f32 = 0.02;
/// The puck's radius and start position.
pub const PUCK_RADIUS: f64 = 0.05;
pub const PUCK_START: [f64; 2] = [0.55, 0.5];
/// Restitution of the puck (and of the walls it bounces off).
const RESTITUTION: f32 = 0.8;
/// The puck's drag (s⁻¹).
const PUCK_DAMPING: f32 = 0.5;
/// Half the room's side: walls at ±1.
pub const ROOM: f64 = 1.0;
const WALL_HALF_THICKNESS: f32 = 0.05;
/// Duration of each phase (s).
pub const PHASE_SECONDS: f64 = 5.0;
/// Recorded positions and the time between two of them (s).
pub const RECORDS: usize = 50;
pub const RECORD_INTERVAL: f64 = 0.1;

const ARM_GROUP: Group = Group::GROUP_1;
const PUCK_GROUP: Group = Group::GROUP_2;
const WALL_GROUP: Group = Group::GROUP_3;

/// How far below the single-joint energy bound [`AirHockey::fitness_min`] lies.
const FITNESS_MARGIN: f64 = 2.0;

/// The finest physics step accepted (s): 100 steps per 0.1 s record, 20 times the default
/// cost of an episode.
pub const MIN_TIME_STEP: f64 = 0.001;

/// The air-hockey task and its simulation settings (the `[air_hockey]` config table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AirHockey {
    /// Physics time step of phase 2 (s); must divide the 0.1 s recording interval.
    pub time_step: f64,
    /// Physics time step of phase 1 (s), when the arm moves alone; must divide 5 s.
    pub phase1_time_step: f64,
    /// Joint motors' stiffness (s⁻², acceleration-based).
    pub motor_stiffness: f64,
    /// Joint motors' damping (s⁻¹, acceleration-based).
    pub motor_damping: f64,
}

impl Default for AirHockey {
    fn default() -> Self {
        Self {
            time_step: 0.02,
            phase1_time_step: 0.1,
            motor_stiffness: 20.0,
            motor_damping: 9.0,
        }
    }
}

/// One episode's world: the arm's joints and links, and the puck.
struct Episode {
    world: PhysicsWorld,
    joints: [ImpulseJointHandle; LINKS],
    links: [RigidBodyHandle; LINKS],
    puck: RigidBodyHandle,
}

/// What an episode records: the puck's 50 centres and the arm's energy.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollout {
    pub records: [[f64; 2]; RECORDS],
    /// Σ over physics steps and joints of ω²·Δt (rad²/s), ω each joint's angular velocity
    /// (its link's relative to the one before) after the step: the task's fitness is its
    /// negative (spec section 16).
    pub energy: f64,
}

impl AirHockey {
    /// Physics steps per 0.1 s record; `None` when the time step does not divide it.
    pub fn steps_per_record(&self) -> Option<usize> {
        let n = RECORD_INTERVAL / self.time_step;
        let rounded = n.round();
        (self.time_step > 0.0 && rounded >= 1.0 && (n - rounded).abs() < 1e-9)
            .then_some(rounded as usize)
    }

    /// Physics steps of phase 1; `None` when its time step does not divide 5 s.
    pub fn phase1_steps(&self) -> Option<usize> {
        let n = PHASE_SECONDS / self.phase1_time_step;
        let rounded = n.round();
        (self.phase1_time_step > 0.0 && rounded >= 1.0 && (n - rounded).abs() < 1e-9)
            .then_some(rounded as usize)
    }

    /// The lowest fitness, −2·4·2·k·min(1/(2c), 5 s)·π² (−175.5 at the default gains):
    /// twice the energy four independent joints would spend on the largest move of each
    /// phase (module docs).
    pub fn fitness_min(&self) -> f64 {
        use std::f64::consts::PI;
        let (k, c) = (self.motor_stiffness, self.motor_damping);
        let per_squared_move = k * (1.0 / (2.0 * c)).min(PHASE_SECONDS);
        -FITNESS_MARGIN * LINKS as f64 * 2.0 * per_squared_move * PI.powi(2)
    }

    /// Checks the settings, naming the one to fix.
    pub fn validate(&self) -> Result<(), String> {
        // Finer steps cost time in proportion and change nothing the records can show.
        for (key, step) in [
            ("time_step", self.time_step),
            ("phase1_time_step", self.phase1_time_step),
        ] {
            if step < MIN_TIME_STEP {
                return Err(format!(
                    "air_hockey.{key} must be at least {MIN_TIME_STEP} s (got {step}); finer steps only slow an episode down"
                ));
            }
        }
        if self.phase1_steps().is_none() {
            return Err(format!(
                "air_hockey.phase1_time_step must divide the 5 s of phase 1, e.g. 0.1 or 0.02 (got {})",
                self.phase1_time_step
            ));
        }
        if self.steps_per_record().is_none() {
            return Err(format!(
                "air_hockey.time_step must divide the 0.1 s recording interval, e.g. 0.02 or 0.01 (got {})",
                self.time_step
            ));
        }
        let gains_ok = self.motor_stiffness > 0.0
            && self.motor_stiffness.is_finite()
            && self.motor_damping >= 0.0
            && self.motor_damping.is_finite();
        if !gains_ok {
            return Err(format!(
                "air_hockey.motor_stiffness must be > 0 and motor_damping ≥ 0 (got {} and {})",
                self.motor_stiffness, self.motor_damping
            ));
        }
        Ok(())
    }

    fn build(&self) -> Episode {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        let walls = InteractionGroups::new(WALL_GROUP, PUCK_GROUP, InteractionTestMode::And);
        let (room, half) = (ROOM as f32 + WALL_HALF_THICKNESS, ROOM as f32 + 0.1);
        for (x, y, hx, hy) in [
            (room, 0.0, WALL_HALF_THICKNESS, half),
            (-room, 0.0, WALL_HALF_THICKNESS, half),
            (0.0, room, half, WALL_HALF_THICKNESS),
            (0.0, -room, half, WALL_HALF_THICKNESS),
        ] {
            world.insert_collider(
                ColliderBuilder::cuboid(hx, hy)
                    .translation(Vector::new(x, y))
                    .restitution(RESTITUTION)
                    .friction(0.0)
                    .collision_groups(walls),
                None,
            );
        }
        let arm = InteractionGroups::new(ARM_GROUP, PUCK_GROUP, InteractionTestMode::And);
        let length = LINK_LENGTH as f32;
        let mut previous = world.insert_body(RigidBodyBuilder::fixed());
        let mut anchor = Vector::ZERO;
        let mut links = [RigidBodyHandle::invalid(); LINKS];
        let joints = std::array::from_fn(|i| {
            let (link, _) = world.insert(
                RigidBodyBuilder::dynamic()
                    .translation(Vector::new(length * i as f32, 0.0))
                    .ccd_enabled(true),
                ColliderBuilder::capsule_from_endpoints(
                    Vector::ZERO,
                    Vector::new(length, 0.0),
                    LINK_RADIUS,
                )
                .density(1.0)
                .friction(0.0)
                .collision_groups(arm),
            );
            let joint = RevoluteJointBuilder::new()
                .local_anchor1(anchor)
                .local_anchor2(Vector::ZERO)
                .contacts_enabled(false)
                .motor_model(MotorModel::AccelerationBased)
                .motor_position(0.0, self.motor_stiffness as f32, self.motor_damping as f32);
            let handle = world.insert_impulse_joint(previous, link, joint);
            links[i] = link;
            previous = link;
            anchor = Vector::new(length, 0.0);
            handle
        });
        let puck_groups =
            InteractionGroups::new(PUCK_GROUP, ARM_GROUP | WALL_GROUP, InteractionTestMode::And);
        let (puck, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(PUCK_START[0] as f32, PUCK_START[1] as f32))
                .linear_damping(PUCK_DAMPING)
                .ccd_enabled(true)
                .enabled(false),
            ColliderBuilder::ball(PUCK_RADIUS as f32)
                .density(1.0)
                .friction(0.0)
                .restitution(RESTITUTION)
                .collision_groups(puck_groups),
        );
        Episode {
            world,
            joints,
            links,
            puck,
        }
    }

    /// Runs an episode: the puck's 50 recorded centres and the arm's energy.
    pub fn simulate(&self, genes: &[f64]) -> Rollout {
        let per_record = self
            .steps_per_record()
            .expect("a validated air-hockey config");
        let phase1 = self.phase1_steps().expect("a validated air-hockey config");
        let mut ep = self.build();
        let mut energy = 0.0;
        ep.world.integration_parameters.dt = self.phase1_time_step as f32;
        ep.set_targets(&genes[..LINKS], self);
        for _ in 0..phase1 {
            energy += ep.step(self.phase1_time_step);
        }
        ep.world.integration_parameters.dt = self.time_step as f32;
        ep.set_targets(&genes[LINKS..], self);
        if let Some(puck) = ep.world.bodies.get_mut(ep.puck) {
            puck.set_enabled(true);
        }
        let mut records = [[0.0; 2]; RECORDS];
        for point in &mut records {
            for _ in 0..per_record {
                energy += ep.step(self.time_step);
            }
            let p = ep.world.bodies[ep.puck].translation();
            *point = [f64::from(p.x), f64::from(p.y)];
        }
        Rollout { records, energy }
    }
}

impl Episode {
    /// One physics step of `dt` seconds; returns its energy, Σ over joints of ω²·dt.
    fn step(&mut self, dt: f64) -> f64 {
        self.world.step();
        let mut before = 0.0;
        let mut energy = 0.0;
        for link in self.links {
            let spin = f64::from(self.world.bodies[link].angvel());
            energy += (spin - before).powi(2) * dt;
            before = spin;
        }
        energy
    }

    fn set_targets(&mut self, targets: &[f64], task: &AirHockey) {
        for (handle, &target) in self.joints.iter().zip(targets) {
            let joint = self
                .world
                .impulse_joints
                .get_mut(*handle, true)
                .expect("the arm's joints exist");
            if let Some(revolute) = joint.data.as_revolute_mut() {
                revolute.set_motor_position(
                    target as f32,
                    task.motor_stiffness as f32,
                    task.motor_damping as f32,
                );
            }
        }
    }
}

impl Task for AirHockey {
    fn genotype_len(&self) -> usize {
        2 * LINKS
    }

    fn gene_bounds(&self) -> (f64, f64) {
        (-std::f64::consts::PI, std::f64::consts::PI)
    }

    /// The fitness is minus the arm's energy, clamped to [`AirHockey::fitness_min`] (which
    /// no episode has been seen to reach; see the module docs).
    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
        let Rollout { records, energy } = self.simulate(genes);
        let last = records[RECORDS - 1];
        let sensory = records.iter().flatten().copied().collect();
        let ground_truth = last.map(|v| v.clamp(-ROOM, ROOM));
        let fitness = (-energy).max(self.fitness_min());
        Some(Evaluation::new(sensory, ground_truth).with_fitness(fitness))
    }

    /// [`AirHockey::fitness_min`] to 0 (an arm that never moves).
    fn fitness_bounds(&self) -> Option<FitnessBounds> {
        Some(FitnessBounds {
            min: self.fitness_min(),
            max: 0.0,
        })
    }

    /// The puck's centre every 0.1 s, interleaved x0, y0, x1, …
    fn sensory_shape(&self) -> SensoryShape {
        SensoryShape::points(Layout::Interleaved)
    }

    /// The puck's final position, in the room.
    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth {
            labels: ["Puck final x".into(), "Puck final y".into()],
            bounds: [(-ROOM, ROOM); 2],
            view: [(-1.05, 1.05); 2],
        })
    }

    /// The original AURORA's budget, 1000 generations of 128; 8 genes allow no full grid,
    /// so the designs are uniform random genotypes (the default [`Task::design`]): 10 000
    /// (as many as the ballistic 100×100 grid) to pretrain on, 50 000 for the reference.
    fn budget(&self) -> Budget {
        Budget {
            generations: 1000,
            offspring: 128,
            pretrain_design: 10_000,
            reference_design: 50_000,
        }
    }

    fn key(&self) -> String {
        format!(
            "air-hockey-dt{}_{}-k{}-c{}",
            self.time_step, self.phase1_time_step, self.motor_stiffness, self.motor_damping
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn task() -> AirHockey {
        AirHockey::default()
    }

    /// The puck's start as the f32 engine holds it.
    fn start() -> [f64; 2] {
        PUCK_START.map(|v| f64::from(v as f32))
    }

    fn moved(records: &[[f64; 2]]) -> bool {
        records.iter().any(|p| *p != start())
    }

    #[test]
    fn the_recorded_trajectory_has_100_interleaved_values() {
        let genes = [0.3, -0.2, 1.0, 0.5, -1.0, 0.4, 0.2, -0.6];
        let e = task().evaluate(&genes).unwrap();
        assert_eq!(e.sensory.len(), 100);
        let records = task().simulate(&genes).records;
        assert_eq!(e.sensory[0..2], records[0]);
        assert_eq!(e.sensory[98..100], records[49]);
        assert_eq!(e.ground_truth, records[49]);
    }

    #[test]
    fn an_arm_held_at_its_start_angles_never_touches_the_puck() {
        // All targets 0: the arm lies along +x, 0.5 below the puck's centre.
        let records = task().simulate(&[0.0; 8]).records;
        assert!(!moved(&records), "{records:?}");
    }

    #[test]
    fn the_puck_does_not_move_before_phase_2() {
        // Phase 1 sweeps the first link from +x to +y, straight through the puck's start
        // position (0.74 from the base, inside the arm's 0.9 reach); phase 2 holds that
        // pose. The puck is not there yet during the sweep, and the final pose (the arm
        // along +y, x ≤ 0.02) is clear of it, so it never moves.
        let genes = [FRAC_PI_2, 0.0, 0.0, 0.0, FRAC_PI_2, 0.0, 0.0, 0.0];
        let records = task().simulate(&genes).records;
        assert!(!moved(&records), "{records:?}");
    }

    #[test]
    fn sweeping_the_arm_through_the_puck_moves_it() {
        // Phase 1 leaves the arm along +x; phase 2 swings it to +y through the puck.
        let genes = [0.0, 0.0, 0.0, 0.0, FRAC_PI_2, 0.0, 0.0, 0.0];
        let records = task().simulate(&genes).records;
        let [x, y] = records[RECORDS - 1];
        let distance = (x - start()[0]).hypot(y - start()[1]);
        assert!(
            distance > 0.1,
            "the puck only moved {distance}: {records:?}"
        );
    }

    #[test]
    fn the_puck_never_leaves_the_room() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let t = task();
        let (lo, hi) = t.gene_bounds();
        let limit = ROOM - PUCK_RADIUS + 1e-3;
        let mut moved_any = 0;
        for _ in 0..200 {
            let genes: Vec<f64> = (0..8).map(|_| rng.random_range(lo..=hi)).collect();
            let records = t.simulate(&genes).records;
            moved_any += usize::from(moved(&records));
            for p in records {
                assert!(
                    p[0].abs() <= limit && p[1].abs() <= limit,
                    "{p:?} for {genes:?}"
                );
            }
        }
        // The property is only worth something if the puck travels.
        assert!(
            moved_any >= 10,
            "only {moved_any} of 200 episodes moved the puck"
        );
    }

    #[test]
    fn an_arm_that_never_moves_spends_no_energy() {
        // All targets 0: every joint is at its target from the start and stays there.
        let e = task().evaluate(&[0.0; 8]).unwrap();
        assert_eq!(e.fitness, Some(0.0));
    }

    #[test]
    fn the_energy_of_a_single_joint_move_is_close_to_the_damped_joint_s() {
        // Only the last joint moves, by π/2 in phase 2: the energy identity of a damped
        // joint, ∫ω² dt = kΔ²/(2c) = 20·(π/2)²/18 = 2.74, holds up to the integrator.
        let genes = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, FRAC_PI_2];
        let energy = task().simulate(&genes).energy;
        let ideal = 20.0 * FRAC_PI_2.powi(2) / 18.0;
        assert!((energy / ideal - 1.0).abs() < 0.2, "{energy} vs {ideal}");
    }

    #[test]
    fn every_episode_lies_inside_the_declared_fitness_bounds() {
        use rand::{Rng, SeedableRng};
        let t = task();
        let bounds = t.fitness_bounds().unwrap();
        assert_eq!(bounds.max, 0.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (lo, hi) = t.gene_bounds();
        // Random genotypes, and the largest moves: every joint by π in both phases, in
        // each combination of directions.
        let mut genotypes: Vec<Vec<f64>> = (0..300)
            .map(|_| (0..8).map(|_| rng.random_range(lo..=hi)).collect())
            .collect();
        for signs in 0..16u32 {
            let first = (0..4).map(|j| if signs >> j & 1 == 1 { hi } else { lo });
            genotypes.push(first.chain([0.0; 4]).collect());
        }
        let mut worst: f64 = 0.0;
        for g in &genotypes {
            let energy = t.simulate(g).energy;
            worst = worst.max(energy);
            let f = t.evaluate(g).unwrap().fitness.unwrap();
            assert!(bounds.contains(f) && f < 0.0, "{f} for {g:?}");
            assert_eq!(f, -energy, "clamped for {g:?}");
        }
        // The largest moves come close to the bound of independent joints (half f_min).
        assert!(worst > 0.8 * -bounds.min / 2.0, "{worst} vs {}", bounds.min);
    }

    #[test]
    fn a_joint_never_moves_more_than_half_a_turn() {
        // The motor's angle error is wrapped to (−π, π]: a target of −π after π is the same
        // pose, so phase 2 costs nothing and the energy is phase 1's π move alone.
        let t = task();
        let wrapped = t.simulate(&[0.0, 0.0, 0.0, PI, 0.0, 0.0, 0.0, -PI]).energy;
        let once = t.simulate(&[0.0, 0.0, 0.0, PI, 0.0, 0.0, 0.0, PI]).energy;
        assert!((wrapped / once - 1.0).abs() < 0.05, "{wrapped} vs {once}");
    }

    #[test]
    fn episodes_are_pure_functions_of_the_genes() {
        let genes = [0.0, 0.0, 0.0, 0.0, FRAC_PI_2, 0.3, -0.2, 0.1];
        assert_eq!(
            task().simulate(&genes).records,
            task().simulate(&genes).records
        );
    }

    #[test]
    fn a_time_step_that_does_not_divide_the_record_interval_is_refused() {
        let bad = AirHockey {
            time_step: 0.03,
            ..AirHockey::default()
        };
        assert!(bad.validate().unwrap_err().contains("air_hockey.time_step"));
        assert_eq!(task().steps_per_record(), Some(5));
    }
}
