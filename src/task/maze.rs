//! The hard maze (Lehman & Stanley 2011) as the original AURORA code runs it (Grillotti &
//! Cully 2022; `docs/spec/maze-spec.md`, whose sources are cited below as \[A\] the
//! AURORA code, \[F\] libfastsim, \[N\] nn2): a two-wheeled robot with three lasers and two
//! bumpers, driven for 2000 steps by a small neural network, seen at the end through a
//! top-view camera.
//!
//! # The world (\[F\] `map.cpp`, `map.hpp`; spec §1)
//! A 200 × 200 bitmap (`assets/maze_hard_rle.txt`, the runs of obstacle pixels of \[A\]
//! `resources/maze_hard.pbm`) over 600 × 600 world units, 3 units a pixel; pixel (0, 0) is
//! the top left and world y points down. A world coordinate v lies in pixel
//! `round(v · 200/600)` (the f32 factor 0.33333334, as libfastsim's `_fx`); a pixel i starts
//! at world `i / _fx`, which is exactly 3i in f32.
//!
//! # The robot (\[F\] `robot.cpp`, `laser.cpp`, `posture.hpp`; spec §2)
//! - Radius 10 units (the XML's `diameter="10"` is passed as the radius), 3 pixels; wheels 20
//!   units apart. Start pose (60, 450, π/4).
//! - Three lasers at +45°, 0° and −45° from the heading, 100 units long, traced pixel by pixel
//!   with libfastsim's Bresenham variant ([`Map::ray`]); a hit at pixel (hx, hy) reads the
//!   distance from the robot to the pixel's corner (3hx, 3hy), no hit reads −1. A fresh robot
//!   reads −1 on every laser: they only update after a move.
//! - `move(dl, dr)`: the arc of a differential drive, α = (dr − dl)/20; the pose collides when
//!   an obstacle pixel lies within 3 pixels (squared distance ≤ 9) of its centre pixel. A
//!   colliding move keeps the new heading but reverts the position (the `hard_maze`
//!   environment's non-sticky walls), and sets the right bumper for an obstacle pixel ahead on
//!   the right (bearing in (0, π/2)) and the left one for (−π/2, 0). The lasers then read at
//!   the final pose.
//!
//! # The controller (\[A\] `gen_mlp.hpp`, \[N\] `af.hpp`, `nn.hpp`; spec §3)
//! 5 inputs (the three laser distances in world units, any reading below 0 or above 100 read
//! as 100, then the left and right bumpers as 0 or 1) → 5 hidden → 2 outputs, every neuron
//! `tanh(5·Σ wᵢxᵢ + b)`, no bias input, no input→output link. nn2 updates all neurons at
//! once, so the outputs see the hidden layer of the step before: `h_t = tanh(5·W₁x_t + b₁)`,
//! `o_t = tanh(5·W₂h_{t−1} + b₂)`, `h_{−1} = 0`. The wheels then move by `5·o₀` (left) and
//! `5·o₁` (right) units.
//!
//! The genotype is sferes2's: **47 genes in [0, 1]**, each mapped to a network parameter
//! `10g − 5` in [−5, 5] (\[S\] `phen/parameters.hpp`), so that polynomial mutation with
//! `mutation = "clip"` (δ added to the gene, then clipped to [0, 1]) is the original's
//! operator exactly. The order is nn2's: the 25 weights input i → hidden j (i-major), the 10
//! weights hidden j → output k (j-major), then the 12 biases in vertex order: inputs 0–4
//! (pass-through neurons, so these 5 genes do nothing), outputs 0–1, hidden 0–4.
//!
//! # An episode (\[A\] `fit_maze.hpp:327-410`; spec §2, §5)
//! 2000 steps of: read the lasers and bumpers left by the last move; at steps 9, 19, …,
//! 1999 record the pose (x, y, θ) (the path observation); clamp the lasers; one controller
//! step; move; add o₀² + o₁² to the power used. Ground truth: the final (x, y), in [0, 600]².
//! Fitness: minus the power, in [−4000, 0] (the original minimises the power used). No
//! controller is dead.
//!
//! # Observations (`maze.observation`; spec §4)
//! - `image` (the paper's): the final top view, rendered once after step 2000 as libfastsim's
//!   display draws it ([`render`]): walls black, free space white, the robot a grey disc of
//!   radius 3 with a red midpoint ring and a green heading line. Read back to [0, 1] and
//!   mean-pooled over 4 × 4 blocks to 50 × 50 × 3, stored planar (all red values row by row,
//!   then green, then blue): [`SensoryShape::image`]. The `cnn` encoder standardises and
//!   resizes it to 32 × 32 (`encoder::cnn`).
//! - `path`: the 200 recorded poses, interleaved x₀, y₀, θ₀, x₁, … (600 values), raw, for
//!   the sequence encoders.
//!
//! # Arithmetic, and where we deviate
//! - The state is f32, as in the original. Where the C++ passes a float to an unqualified
//!   `<cmath>` name (`cos`, `sin`, `tanh`, `atan2` in `posture.hpp`, `robot.cpp`, nn2's
//!   `af.hpp`), we read it as the C library's double function, so those are computed in f64
//!   and rounded to f32; `cosf`/`sinf` (the lasers) are f32. The power sums in f32 with the
//!   squares in f64 (`std::pow(float, 2)` is a double). nn2's weighted sum is an Eigen dot
//!   product whose association we do not know; we sum in input order. Results therefore
//!   agree with the original's in distribution, not necessarily to the bit.
//! - The genes are f64 (mutated in f64) and rounded to f32 when mapped; sferes2 stores f32.
//! - libfastsim never reads the bitmap's last byte, so pixels (192..199, 199) come out free;
//!   they lie inside the 3-pixel border and no robot can reach them, so we read the map as
//!   drawn.
//! - The robot's fill colour is (127, 127, 127): the original's `Robot` constructor leaves
//!   the colour unset (spec §4, unconfirmed). The original reads the screen back transposed
//!   and probably in BGR order; we keep the natural orientation and RGB, a fixed permutation
//!   of the encoder's input values that the CNN's layers absorb exactly (its convolutions and
//!   pooling are the same under a transpose, its dense layers under a reordering, and its
//!   initialisation draws every weight alike).

use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use super::{Budget, Evaluation, FitnessBounds, GroundTruth, Layout, SensoryShape, Task, View};

/// The wall bitmap, as runs of obstacle pixels per row (\[A\] `resources/maze_hard.pbm`).
const MAP_RLE: &str = include_str!("../../assets/maze_hard_rle.txt");

/// Pixels per side of the bitmap.
pub const PIXELS: usize = 200;
/// World units per side (`LS_maze_hard.xml`: `size="600"`).
pub const WORLD: f64 = 600.0;
/// libfastsim's pixels per world unit, `_w / _real_w` in f32.
const FX: f32 = 200.0 / 600.0;
/// The robot's radius in world units, and in pixels (`real_to_pixel(10)`).
pub const RADIUS: f32 = 10.0;
const RADIUS_PIXELS: i32 = 3;
/// Distance between the wheels: twice the radius (`robot.cpp:34`).
const WHEELS: f32 = 2.0 * RADIUS;
/// The lasers' range in world units.
pub const LASER_RANGE: f32 = 100.0;
/// The lasers' angles from the heading: 45/180·π in f32, as `settings.cpp` converts them.
const LASER_ANGLES: [f32; 3] = [(0.25 * PI) as f32, 0.0, (-0.25 * PI) as f32];
/// The start pose (`LS_maze_hard.xml`: x 60, y 450, θ 45°).
pub const START: [f32; 3] = [60.0, 450.0, (0.25 * PI) as f32];
/// Steps of an episode.
pub const STEPS: usize = 2000;
/// Steps between two recorded poses of the path observation.
pub const PATH_PERIOD: usize = 10;
/// Recorded poses of the path observation.
pub const PATH_POINTS: usize = STEPS / PATH_PERIOD;
/// Genes of a controller: 35 weights and 12 biases.
pub const GENES: usize = INPUTS * HIDDEN + HIDDEN * OUTPUTS + INPUTS + OUTPUTS + HIDDEN;
const INPUTS: usize = 5;
const HIDDEN: usize = 5;
const OUTPUTS: usize = 2;
/// nn2's `AfTanh::lambda`.
const LAMBDA: f32 = 5.0;
/// Wheel displacement per unit of output (`fit_maze.hpp:382`).
const SPEED: f32 = 5.0;
/// Side of the pooled image, and the pooling block.
pub const IMAGE_SIDE: usize = PIXELS / POOL;
const POOL: usize = 4;
/// Colour channels of the image.
pub const COLOURS: usize = 3;

/// RGB colours of the rendering (spec §4).
pub const WALL: [u8; 3] = [0, 0, 0];
pub const FREE: [u8; 3] = [255, 255, 255];
pub const BODY: [u8; 3] = [127, 127, 127];
pub const RING: [u8; 3] = [255, 0, 0];
pub const HEADING: [u8; 3] = [0, 255, 0];

/// The pixels within the robot's radius of its centre pixel, `i² + j² ≤ 9` (`robot.cpp:73-90`).
const DISC: [(i32, i32); 29] = disc_offsets();

const fn disc_offsets() -> [(i32, i32); 29] {
    let mut out = [(0, 0); 29];
    let mut n = 0;
    let mut j = -RADIUS_PIXELS;
    while j <= RADIUS_PIXELS {
        let mut i = -RADIUS_PIXELS;
        while i <= RADIUS_PIXELS {
            if i * i + j * j <= RADIUS_PIXELS * RADIUS_PIXELS {
                out[n] = (i, j);
                n += 1;
            }
            i += 1;
        }
        j += 1;
    }
    out
}

/// `atan2(j, i)` of each pixel of [`DISC`]: the bearing of an obstacle pixel there from the
/// robot's centre, which the bumpers compare with the heading.
fn disc_bearings() -> &'static [f64; 29] {
    static BEARINGS: OnceLock<[f64; 29]> = OnceLock::new();
    BEARINGS.get_or_init(|| DISC.map(|(i, j)| f64::from(j).atan2(f64::from(i))))
}

/// libfastsim's `real_to_pixel`: `(unsigned) roundf(v · _fx)` (negative values, which only a
/// laser's end point takes, come out as the negative pixel on the machines it runs on).
pub fn to_pixel(v: f32) -> i32 {
    // `roundf` without the library call: truncate, then step away from zero on a fraction of
    // one half or more (exact: the fraction of a float is a float).
    let p = v * FX;
    let t = p as i32;
    let fraction = p - t as f32;
    if fraction >= 0.5 {
        t + 1
    } else if fraction <= -0.5 {
        t - 1
    } else {
        t
    }
}

/// libfastsim's `pixel_to_real` of a pixel index: exactly 3i for the map's pixels.
fn to_world(i: i32) -> f32 {
    i as f32 / FX
}

/// `Posture::normalize_angle` on a float: compared with and shifted by 2π in double.
fn wrap_f32(a: f32) -> f32 {
    let mut a = a;
    while f64::from(a) > PI {
        a = (f64::from(a) - 2.0 * PI) as f32;
    }
    while f64::from(a) < -PI {
        a = (f64::from(a) + 2.0 * PI) as f32;
    }
    a
}

/// `Posture::normalize_angle` on a double.
fn wrap_f64(mut a: f64) -> f64 {
    while a > PI {
        a -= 2.0 * PI;
    }
    while a < -PI {
        a += 2.0 * PI;
    }
    a
}

/// The maze's bitmap, and which robot centres collide.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    /// Row-major: `obstacle[y·200 + x]`.
    obstacle: Vec<bool>,
    /// Whether a robot centred on the pixel touches an obstacle (precomputed from [`DISC`]).
    colliding: Vec<bool>,
    /// Chebyshev distance from the pixel to the nearest blocked pixel (obstacle or outside
    /// the map), at most 255: [`Map::ray`] checks nothing closer than that.
    clearance: Vec<u8>,
    /// The top view without a robot, and its pooling ([`top_view`] starts from them).
    bare: Picture,
    pooled: Vec<f64>,
}

impl Map {
    /// The hard maze, parsed once.
    pub fn hard() -> &'static Map {
        static MAP: OnceLock<Map> = OnceLock::new();
        MAP.get_or_init(|| Map::parse(MAP_RLE).expect("the bundled bitmap parses"))
    }

    /// A map from lines `y: x0-x1 x2-x3 …` of inclusive obstacle runs (`#` lines are comments).
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut obstacle = vec![false; PIXELS * PIXELS];
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let bad = || format!("map line {}: {line:?} is not `y: x0-x1 …`", n + 1);
            let (y, runs) = line.split_once(':').ok_or_else(bad)?;
            let y: usize = y.trim().parse().map_err(|_| bad())?;
            for run in runs.split_whitespace() {
                let (a, b) = run.split_once('-').ok_or_else(bad)?;
                let (a, b): (usize, usize) =
                    (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
                if y >= PIXELS || a > b || b >= PIXELS {
                    return Err(bad());
                }
                obstacle[y * PIXELS + a..=y * PIXELS + b].fill(true);
            }
        }
        let bare: Picture = obstacle
            .iter()
            .map(|&o| if o { WALL } else { FREE })
            .collect();
        let mut map = Self {
            clearance: clearance(&obstacle),
            obstacle,
            colliding: Vec::new(),
            pooled: pool(&bare),
            bare,
        };
        map.colliding = (0..PIXELS * PIXELS)
            .map(|p| {
                let (x, y) = ((p % PIXELS) as i32, (p / PIXELS) as i32);
                DISC.iter().any(|&(i, j)| map.blocked(x + i, y + j))
            })
            .collect();
        Ok(map)
    }

    /// Whether pixel (x, y) is an obstacle (false outside the map).
    pub fn is_obstacle(&self, x: i32, y: i32) -> bool {
        Self::inside(x, y) && self.obstacle[y as usize * PIXELS + x as usize]
    }

    fn inside(x: i32, y: i32) -> bool {
        (0..PIXELS as i32).contains(&x) && (0..PIXELS as i32).contains(&y)
    }

    /// `Map::_try_pixel`: outside the map or an obstacle.
    fn blocked(&self, x: i32, y: i32) -> bool {
        !Self::inside(x, y) || self.obstacle[y as usize * PIXELS + x as usize]
    }

    /// Whether a robot centred on pixel (x, y) touches an obstacle (or leaves the map).
    pub fn collides(&self, x: i32, y: i32) -> bool {
        !Self::inside(x, y) || self.colliding[y as usize * PIXELS + x as usize]
    }

    /// `Map::check_inter_pixel` (`map.cpp:107-202`, its swapped axis names restated): the
    /// first blocked pixel met from `from` to `to`, checking the extra side cell of every
    /// diagonal step so that no wall is crossed at a corner; `None` when there is none (and
    /// always when `from == to`).
    pub fn ray(&self, from: (i32, i32), to: (i32, i32)) -> Option<(i32, i32)> {
        self.trace(from, to, |x, y| {
            if Self::inside(x, y) {
                self.clearance[y as usize * PIXELS + x as usize].into()
            } else {
                0
            }
        })
    }

    /// [`Map::ray`], skipping the checks that `clearance` (a lower bound on the Chebyshev
    /// distance from a pixel to the nearest blocked one) rules out: every cell a step checks
    /// (its own and the side cell) lies within one pixel of the cell before, so after a free
    /// cell of clearance c the next c − 1 steps meet nothing. The result is the same for any
    /// such bound (1 everywhere checks every cell, as libfastsim does).
    fn trace(
        &self,
        from: (i32, i32),
        to: (i32, i32),
        clearance: impl Fn(i32, i32) -> i32,
    ) -> Option<(i32, i32)> {
        let mut hit = self.blocked(from.0, from.1);
        let mut skip = if hit {
            0
        } else {
            clearance(from.0, from.1) - 1
        };
        // The routine steps along the major axis (Y when |ΔY| ≥ |ΔX|) and now and then
        // along the minor one; `xy` maps (major, minor) back to (X, Y).
        let y_major = (to.1 - from.1).abs() >= (to.0 - from.0).abs();
        let xy = |major: i32, minor: i32| {
            if y_major {
                (minor, major)
            } else {
                (major, minor)
            }
        };
        let (mut major, mut minor) = xy(from.0, from.1);
        let (end_major, end_minor) = xy(to.0, to.1);
        let (d_major, d_minor) = (end_major - major, end_minor - minor);
        let s_major = if d_major < 0 { -1 } else { 1 };
        let s_minor = if d_minor < 0 { -1 } else { 1 };
        let (a_major, a_minor) = (d_major.abs(), d_minor.abs());
        let blocked = |major: i32, minor: i32| {
            let (x, y) = xy(major, minor);
            self.blocked(x, y)
        };
        let (mut error, mut previous) = (a_major, a_major);
        let mut left = a_major;
        while left > 0 {
            // `skip` steps at once: the error stays in (0, 2a_major] after each, so they
            // take ⌊(error + 2k·a_minor − 1)/2a_major⌋ minor steps.
            let k = skip.clamp(0, left - 1);
            if k > 0 {
                let minor_steps = (error + 2 * k * a_minor - 1) / (2 * a_major);
                major += k * s_major;
                minor += minor_steps * s_minor;
                error += 2 * k * a_minor - 2 * minor_steps * a_major;
                previous = error;
                left -= k;
            }
            left -= 1;
            major += s_major;
            error += 2 * a_minor;
            if error > 2 * a_major {
                minor += s_minor;
                error -= 2 * a_major;
                // The side cell: the one before the minor step, or the one before the major
                // step, or both when the line passes through their corner.
                match (error + previous).cmp(&(2 * a_major)) {
                    std::cmp::Ordering::Less => hit |= blocked(major, minor - s_minor),
                    std::cmp::Ordering::Greater => hit |= blocked(major - s_major, minor),
                    std::cmp::Ordering::Equal => {
                        hit |= blocked(major, minor - s_minor) | blocked(major - s_major, minor)
                    }
                }
            }
            hit |= blocked(major, minor);
            previous = error;
            let (x, y) = xy(major, minor);
            if hit {
                return Some((x, y));
            }
            skip = clearance(x, y) - 1;
        }
        None
    }
}

/// The Chebyshev distance transform of a bitmap, the outside counting as blocked: two
/// passes of the 8-neighbour chamfer with unit steps, which is exact for that distance.
fn clearance(obstacle: &[bool]) -> Vec<u8> {
    let n = PIXELS as i32;
    let mut d: Vec<i32> = (0..PIXELS * PIXELS)
        .map(|p| {
            let (x, y) = ((p % PIXELS) as i32, (p / PIXELS) as i32);
            // The nearest outside pixel.
            let edge = (x + 1).min(y + 1).min(n - x).min(n - y);
            if obstacle[p] {
                0
            } else {
                edge
            }
        })
        .collect();
    let at = |x: i32, y: i32| y as usize * PIXELS + x as usize;
    let forward = [(-1, -1), (0, -1), (1, -1), (-1, 0)];
    for y in 0..n {
        for x in 0..n {
            for (dx, dy) in forward {
                let (a, b) = (x + dx, y + dy);
                if Map::inside(a, b) {
                    d[at(x, y)] = d[at(x, y)].min(d[at(a, b)] + 1);
                }
            }
        }
    }
    for y in (0..n).rev() {
        for x in (0..n).rev() {
            for (dx, dy) in forward {
                let (a, b) = (x - dx, y - dy);
                if Map::inside(a, b) {
                    d[at(x, y)] = d[at(x, y)].min(d[at(a, b)] + 1);
                }
            }
        }
    }
    d.into_iter().map(|v| v.min(255) as u8).collect()
}

/// The robot's pose and sensors (f32, as libfastsim).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Robot {
    pub x: f32,
    pub y: f32,
    /// Heading in [−π, π]; 0 points to +x, π/2 to +y (down the image).
    pub theta: f32,
    /// The lasers' readings at +45°, 0°, −45°: world units to the hit, or −1.
    pub lasers: [f32; 3],
    pub left_bumper: bool,
    pub right_bumper: bool,
}

impl Robot {
    /// A robot at a pose, its lasers not yet read (−1) and no bumper pressed.
    pub fn at(x: f32, y: f32, theta: f32) -> Self {
        Self {
            x,
            y,
            theta,
            lasers: [-1.0; 3],
            left_bumper: false,
            right_bumper: false,
        }
    }

    /// The robot at the maze's start.
    pub fn start() -> Self {
        Self::at(START[0], START[1], START[2])
    }

    /// The pixel of its centre.
    pub fn pixel(&self) -> (i32, i32) {
        (to_pixel(self.x), to_pixel(self.y))
    }

    /// `Robot::move` with non-sticky walls: the wheels advance `dl` and `dr` units.
    pub fn drive(&mut self, map: &Map, dl: f32, dr: f32) {
        self.drive_with(map, dl, dr, &mut Memo::default());
    }

    /// [`Robot::drive`], reusing what `memo` kept of the moves before.
    fn drive_with(&mut self, map: &Map, dl: f32, dr: f32, memo: &mut Memo) {
        let (x, y, theta) = arc_with(self.x, self.y, self.theta, dl, dr, memo);
        let (cx, cy) = (to_pixel(x), to_pixel(y));
        self.left_bumper = false;
        self.right_bumper = false;
        if map.collides(cx, cy) {
            // The bumpers from the obstacle pixels of the tentative pose (`robot.cpp:98-113`).
            for (&(i, j), &bearing) in DISC.iter().zip(disc_bearings()) {
                if map.blocked(cx + i, cy + j) {
                    let a = wrap_f64(bearing - f64::from(theta));
                    self.right_bumper |= a > 0.0 && a < FRAC_PI_2;
                    self.left_bumper |= a < 0.0 && a > -FRAC_PI_2;
                }
            }
        } else {
            self.x = x;
            self.y = y;
        }
        self.theta = theta;
        self.read_lasers_with(map, memo);
    }

    /// `Laser::update` for the three lasers at the current pose.
    pub fn read_lasers(&mut self, map: &Map) {
        self.read_lasers_with(map, &mut Memo::default());
    }

    /// [`Robot::read_lasers`], reusing what `memo` kept of the readings before.
    fn read_lasers_with(&mut self, map: &Map, memo: &mut Memo) {
        let from = self.pixel();
        let lasers = self.lasers.iter_mut().zip(LASER_ANGLES);
        for ((reading, angle), (trig, ray)) in lasers.zip(&mut memo.lasers) {
            let heading = angle + self.theta;
            let (cos, sin) = trig.get(heading.to_bits().into(), || (heading.cos(), heading.sin()));
            let x2 = cos * LASER_RANGE + self.x;
            let y2 = sin * LASER_RANGE + self.y;
            let to = (to_pixel(x2), to_pixel(y2));
            let key = [from.0, from.1, to.0, to.1].map(|v| v as u16 as u64);
            let key = key[0] | key[1] << 16 | key[2] << 32 | key[3] << 48;
            *reading = match ray.get(key, || map.ray(from, to)) {
                Some((hx, hy)) => {
                    let (px, py) = (self.x - to_world(hx), self.y - to_world(hy));
                    (px * px + py * py).sqrt()
                }
                None => -1.0,
            };
        }
    }
}

/// `Posture::move`: the pose after the wheels advance `dl` and `dr` units (f32, the
/// trigonometry in double as the unqualified `cos` and `sin` of `posture.hpp`).
pub fn arc(x: f32, y: f32, theta: f32, dl: f32, dr: f32) -> (f32, f32, f32) {
    arc_with(x, y, theta, dl, dr, &mut Memo::default())
}

/// [`arc`], reusing what `memo` kept of the moves before.
fn arc_with(x: f32, y: f32, theta: f32, dl: f32, dr: f32, memo: &mut Memo) -> (f32, f32, f32) {
    let sincos = |v: f64| (v.cos(), v.sin());
    let alpha = (dr - dl) / WHEELS;
    if f64::from(alpha).abs() > 1e-10 {
        let r = dl / alpha + WHEELS / 2.0;
        let a = f64::from(alpha);
        let (cos_a, sin_a) = memo.turn.get(a.to_bits(), || sincos(a));
        let dx = ((cos_a - 1.0) * f64::from(r)) as f32;
        let dy = (sin_a * f64::from(r)) as f32;
        // Rotated by θ − π/2 (computed in double, passed as a float).
        let phi = f64::from((f64::from(theta) - FRAC_PI_2) as f32);
        let (cos_p, sin_p) = memo.rotation.get(phi.to_bits(), || sincos(phi));
        let rx = (cos_p * f64::from(dx) - sin_p * f64::from(dy)) as f32;
        let ry = (cos_p * f64::from(dy) + sin_p * f64::from(dx)) as f32;
        (rx + x, ry + y, wrap_f32(wrap_f32(alpha) + theta))
    } else {
        let t = f64::from(theta);
        let (cos_t, sin_t) = memo.heading.get(t.to_bits(), || sincos(t));
        let rx = (f64::from(dl) * cos_t) as f32;
        let ry = (f64::from(dl) * sin_t) as f32;
        (rx + x, ry + y, wrap_f32(0.0 + theta))
    }
}

/// The last answer of a pure function, by the bits of its argument: a robot driving straight
/// or turning at a steady rate asks the same cosines, sines and rays step after step, and
/// reusing them changes no bit.
#[derive(Clone, Copy, Debug, Default)]
struct Last<V>(Option<(u64, V)>);

impl<V: Copy> Last<V> {
    fn get(&mut self, key: u64, compute: impl FnOnce() -> V) -> V {
        match self.0 {
            Some((k, v)) if k == key => v,
            _ => {
                let v = compute();
                self.0 = Some((key, v));
                v
            }
        }
    }
}

/// What an episode's moves reuse from the step before: the trigonometry of [`arc`] (of the
/// turn α, of the rotation θ − π/2, of a straight move's θ) and each laser's cosine and sine
/// and ray (by its start and end pixels).
#[derive(Debug, Default)]
struct Memo {
    turn: Last<(f64, f64)>,
    rotation: Last<(f64, f64)>,
    heading: Last<(f64, f64)>,
    lasers: [LaserMemo; 3],
}

/// A laser's cosine and sine of its heading, and its ray's hit (see [`Memo`]).
type LaserMemo = (Last<(f32, f32)>, Last<Option<(i32, i32)>>);

/// nn2's `tanh` of a float potential: the double function, rounded to f32. Beyond ±10 that
/// is ±1 (the double is within 5·10⁻⁹ of it, under half an f32 ulp), so the call is skipped
/// there (checked for every float in [10, 64) and beyond).
fn tanh(p: f32) -> f32 {
    if p >= SATURATED {
        1.0
    } else if p <= -SATURATED {
        -1.0
    } else {
        f64::from(p).tanh() as f32
    }
}

/// Where [`tanh`] rounds to ±1.
const SATURATED: f32 = 10.0;

/// The 5-5-2 controller of a genotype, with its hidden state.
#[derive(Clone, Debug, PartialEq)]
pub struct Controller {
    /// `input_hidden[i][j]`: input i → hidden j.
    input_hidden: [[f32; HIDDEN]; INPUTS],
    /// `hidden_output[j][k]`: hidden j → output k.
    hidden_output: [[f32; OUTPUTS]; HIDDEN],
    output_bias: [f32; OUTPUTS],
    hidden_bias: [f32; HIDDEN],
    /// The hidden layer's outputs of the previous step.
    hidden: [f32; HIDDEN],
}

impl Controller {
    /// The network of 47 genes in [0, 1] (module docs for their order and mapping).
    pub fn new(genes: &[f64]) -> Self {
        assert_eq!(genes.len(), GENES, "a maze controller has {GENES} genes");
        let p: Vec<f32> = genes.iter().map(|&g| (g as f32) * 10.0 - 5.0).collect();
        let mut c = Self {
            input_hidden: [[0.0; HIDDEN]; INPUTS],
            hidden_output: [[0.0; OUTPUTS]; HIDDEN],
            output_bias: [0.0; OUTPUTS],
            hidden_bias: [0.0; HIDDEN],
            hidden: [0.0; HIDDEN],
        };
        let mut at = p.iter().copied();
        for row in c.input_hidden.iter_mut() {
            row.iter_mut()
                .for_each(|w| *w = at.next().expect("47 genes"));
        }
        for row in c.hidden_output.iter_mut() {
            row.iter_mut()
                .for_each(|w| *w = at.next().expect("47 genes"));
        }
        // The input neurons' biases exist but are never used.
        at.by_ref().take(INPUTS).for_each(drop);
        c.output_bias
            .iter_mut()
            .for_each(|b| *b = at.next().expect("47 genes"));
        c.hidden_bias
            .iter_mut()
            .for_each(|b| *b = at.next().expect("47 genes"));
        c
    }

    /// One synchronous step: the outputs from the hidden layer of the step before, then the
    /// hidden layer from `input`.
    pub fn step(&mut self, input: &[f32; INPUTS]) -> [f32; OUTPUTS] {
        let out = std::array::from_fn(|k| {
            let mut p = 0.0f32;
            for j in 0..HIDDEN {
                p += self.hidden_output[j][k] * self.hidden[j];
            }
            tanh(p * LAMBDA + self.output_bias[k])
        });
        self.hidden = std::array::from_fn(|j| {
            let mut p = 0.0f32;
            for (i, x) in input.iter().enumerate() {
                p += self.input_hidden[i][j] * x;
            }
            tanh(p * LAMBDA + self.hidden_bias[j])
        });
        out
    }
}

/// What an episode leaves: the final robot, the power used and the recorded path.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollout {
    pub robot: Robot,
    /// Σ over the steps of o₀² + o₁² (f32, the squares in f64).
    pub power: f32,
    /// (x, y, θ) before the moves of steps 9, 19, …, 1999.
    pub path: Vec<[f32; 3]>,
}

/// Runs a controller of 47 genes for the episode's 2000 steps from the start.
///
/// A step is a function of the state it starts from (the pose, the sensors left by the last
/// move and the controller's hidden layer) alone, so once a step leaves that state exactly as
/// it found it (bit for bit: a robot pushing straight into a wall with both outputs
/// saturated, say) every later step repeats it. From there only the power (summed step by
/// step, as ever) and the recorded path are carried on, with the outputs of that step: the
/// same result as stepping on, without the lasers and the network.
pub fn simulate(genes: &[f64]) -> Rollout {
    episode(genes, true).0
}

/// The episode, with or without the shortcut past a fixed point, and the step after which
/// the shortcut took over.
fn episode(genes: &[f64], shortcut: bool) -> (Rollout, Option<usize>) {
    let map = Map::hard();
    let mut robot = Robot::start();
    let mut controller = Controller::new(genes);
    let mut power = 0.0f32;
    let mut path = Vec::with_capacity(PATH_POINTS);
    let mut memo = Memo::default();
    let mut step = 0;
    // The state the coming step starts from (the last step's end).
    let mut before = State::of(&robot, &controller);
    while step < STEPS {
        if step % PATH_PERIOD == PATH_PERIOD - 1 {
            path.push([robot.x, robot.y, robot.theta]);
        }
        let [a, b, c] = robot.lasers;
        let mut input = [a, b, c, robot.left_bumper.into(), robot.right_bumper.into()];
        for d in &mut input[..3] {
            if *d < 0.0 || *d > LASER_RANGE {
                *d = LASER_RANGE;
            }
        }
        let [o0, o1] = controller.step(&input);
        robot.drive_with(map, o0 * SPEED, o1 * SPEED, &mut memo);
        let used = f64::from(o0).powi(2) + f64::from(o1).powi(2);
        power = (f64::from(power) + used) as f32;
        step += 1;
        if !shortcut {
            continue;
        }
        let after = State::of(&robot, &controller);
        if after == before {
            for later in step..STEPS {
                if later % PATH_PERIOD == PATH_PERIOD - 1 {
                    path.push([robot.x, robot.y, robot.theta]);
                }
                power = (f64::from(power) + used) as f32;
            }
            return (Rollout { robot, power, path }, Some(step));
        }
        before = after;
    }
    (Rollout { robot, power, path }, None)
}

/// The bits a step starts from: the robot's pose and sensors and the controller's hidden
/// layer (its weights never change).
#[derive(PartialEq)]
struct State([u32; 8 + HIDDEN]);

impl State {
    fn of(robot: &Robot, controller: &Controller) -> Self {
        let mut bits = [0; 8 + HIDDEN];
        let pose = [robot.x, robot.y, robot.theta];
        for (b, v) in bits.iter_mut().zip(pose.iter().chain(&robot.lasers)) {
            *b = v.to_bits();
        }
        bits[6] = robot.left_bumper.into();
        bits[7] = robot.right_bumper.into();
        for (b, h) in bits[8..].iter_mut().zip(&controller.hidden) {
            *b = h.to_bits();
        }
        Self(bits)
    }
}

/// A 200 × 200 RGB top view, row-major.
pub type Picture = Vec<[u8; 3]>;

/// The screen after `DisplaySurface::update` (\[A\] `fit_maze.hpp:40-98`): the map, then the
/// robot's disc, its red ring and its green heading line.
pub fn render(map: &Map, robot: &Robot) -> Picture {
    let mut picture = map.bare.clone();
    let (cx, cy) = robot.pixel();
    disc(&mut picture, cx, cy, RADIUS_PIXELS, BODY);
    circle(&mut picture, cx, cy, RADIUS_PIXELS, RING);
    let r = RADIUS_PIXELS as f32;
    // `(int) (r * cosf(theta) + x)`: truncated, the centre as a float.
    let end = (
        (r * robot.theta.cos() + cx as f32) as i32,
        (r * robot.theta.sin() + cy as f32) as i32,
    );
    line(&mut picture, (cx, cy), end, HEADING);
    picture
}

/// `Display::_put_pixel`: nothing outside the surface.
fn put(picture: &mut Picture, x: i32, y: i32, colour: [u8; 3]) {
    if Map::inside(x, y) {
        picture[y as usize * PIXELS + x as usize] = colour;
    }
}

/// `Display::_line` (`display.cpp:90-138`): both ends clamped to the surface and included.
fn line(picture: &mut Picture, (x0, y0): (i32, i32), (x1, y1): (i32, i32), colour: [u8; 3]) {
    let last = PIXELS as i32 - 1;
    let (mut x0, mut y0) = (x0.clamp(0, last), y0.clamp(0, last));
    let (x1, y1) = (x1.clamp(0, last), y1.clamp(0, last));
    let (mut dx, mut dy) = (x1 - x0, y1 - y0);
    let stepx = if dx < 0 { -1 } else { 1 };
    let stepy = if dy < 0 { -1 } else { 1 };
    dx = dx.abs() << 1;
    dy = dy.abs() << 1;
    put(picture, x0, y0, colour);
    if dx > dy {
        let mut fraction = dy - (dx >> 1);
        while x0 != x1 {
            if fraction >= 0 {
                y0 += stepy;
                fraction -= dx;
            }
            x0 += stepx;
            fraction += dy;
            put(picture, x0, y0, colour);
        }
    } else {
        let mut fraction = dx - (dy >> 1);
        while y0 != y1 {
            if fraction >= 0 {
                x0 += stepx;
                fraction -= dy;
            }
            y0 += stepy;
            fraction += dx;
            put(picture, x0, y0, colour);
        }
    }
}

/// `Display::_disc`: a filled disc drawn as horizontal and vertical lines.
fn disc(picture: &mut Picture, x0: i32, y0: i32, radius: i32, colour: [u8; 3]) {
    let (mut f, mut ddf_x, mut ddf_y) = (1 - radius, 1, -2 * radius);
    let (mut x, mut y) = (0, radius);
    line(picture, (x0, y0 - radius), (x0, y0 + radius), colour);
    line(picture, (x0 - radius, y0), (x0 + radius, y0), colour);
    while x < y {
        if f >= 0 {
            y -= 1;
            ddf_y += 2;
            f += ddf_y;
        }
        x += 1;
        ddf_x += 2;
        f += ddf_x;
        line(picture, (x0 - x, y0 + y), (x0 + x, y0 + y), colour);
        line(picture, (x0 - x, y0 - y), (x0 + x, y0 - y), colour);
        line(picture, (x0 - y, y0 + x), (x0 + y, y0 + x), colour);
        line(picture, (x0 - y, y0 - x), (x0 + y, y0 - x), colour);
    }
}

/// `Display::_circle`: the midpoint circle.
fn circle(picture: &mut Picture, cx: i32, cy: i32, radius: i32, colour: [u8; 3]) {
    let points = |picture: &mut Picture, x: i32, y: i32| {
        let mut p = |px, py| put(picture, px, py, colour);
        if x == 0 {
            p(cx, cy + y);
            p(cx, cy - y);
            p(cx + y, cy);
            p(cx - y, cy);
        } else if x == y {
            p(cx + x, cy + y);
            p(cx - x, cy + y);
            p(cx + x, cy - y);
            p(cx - x, cy - y);
        } else if x < y {
            for (a, b) in [(x, y), (y, x)] {
                p(cx + a, cy + b);
                p(cx - a, cy + b);
                p(cx + a, cy - b);
                p(cx - a, cy - b);
            }
        }
    };
    let (mut x, mut y) = (0, radius);
    let mut p = (5 - radius * 4) / 4;
    points(picture, x, y);
    while x < y {
        x += 1;
        if p < 0 {
            p += 2 * x + 1;
        } else {
            y -= 1;
            p += 2 * (x - y) + 1;
        }
        points(picture, x, y);
    }
}

/// The picture read back to [0, 1] and mean-pooled over 4 × 4 blocks: 50 × 50 × 3, planar
/// (channel after channel, each row after row), as [`SensoryShape::image`] lays it out.
pub fn pool(picture: &Picture) -> Vec<f64> {
    let mut out = vec![0.0; COLOURS * IMAGE_SIDE * IMAGE_SIDE];
    for by in 0..IMAGE_SIDE {
        for bx in 0..IMAGE_SIDE {
            pool_block(picture, bx, by, &mut out);
        }
    }
    out
}

/// One 4 × 4 block of [`pool`].
fn pool_block(picture: &Picture, bx: usize, by: usize, out: &mut [f64]) {
    let plane = IMAGE_SIDE * IMAGE_SIDE;
    let mut sums = [0u32; COLOURS];
    for y in by * POOL..(by + 1) * POOL {
        for x in bx * POOL..(bx + 1) * POOL {
            let px = picture[y * PIXELS + x];
            (0..COLOURS).for_each(|c| sums[c] += u32::from(px[c]));
        }
    }
    for (c, sum) in sums.iter().enumerate() {
        out[c * plane + by * IMAGE_SIDE + bx] = f64::from(*sum) / (255.0 * 16.0);
    }
}

/// Pixels around the robot's centre pixel that [`render`] may paint: its disc and ring
/// reach 3, the heading line ends within 3 (one more kept for safety).
const DRAWN: i32 = RADIUS_PIXELS + 1;

/// `pool(&render(map, robot))`, pooling only the blocks the robot is drawn on and copying
/// the rest from the bare map's pooling (same values: a block's mean reads its own pixels).
pub fn top_view(map: &Map, robot: &Robot) -> Vec<f64> {
    let picture = render(map, robot);
    let mut out = map.pooled.clone();
    let (cx, cy) = robot.pixel();
    let last = PIXELS as i32 - 1;
    let blocks = |c: i32| {
        let block = |v: i32| v.clamp(0, last) as usize / POOL;
        block(c - DRAWN)..=block(c + DRAWN)
    };
    for by in blocks(cy) {
        for bx in blocks(cx) {
            pool_block(&picture, bx, by, &mut out);
        }
    }
    out
}

/// What the encoders see of an episode (the `[maze]` table's `observation`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Observation {
    /// The final top view, 50 × 50 × 3 (the paper's).
    #[default]
    Image,
    /// (x, y, θ) every 10 steps, interleaved (for the sequence encoders).
    Path,
}

/// The maze task and its settings (the `[maze]` config table).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Maze {
    pub observation: Observation,
}

impl Task for Maze {
    fn genotype_len(&self) -> usize {
        GENES
    }

    /// sferes2's genes; the network parameters are `10g − 5` (module docs).
    fn gene_bounds(&self) -> (f64, f64) {
        (0.0, 1.0)
    }

    fn evaluate(&self, genes: &[f64]) -> Option<Evaluation> {
        let Rollout { robot, power, path } = simulate(genes);
        let sensory = match self.observation {
            Observation::Image => top_view(Map::hard(), &robot),
            Observation::Path => path.iter().flatten().map(|&v| f64::from(v)).collect(),
        };
        let ground_truth = [f64::from(robot.x), f64::from(robot.y)];
        Some(Evaluation::new(sensory, ground_truth).with_fitness(-f64::from(power)))
    }

    /// The final top view at full resolution (before pooling).
    fn view(&self, genes: &[f64]) -> Option<View> {
        Some(View {
            width: PIXELS,
            height: PIXELS,
            rgb: render(Map::hard(), &simulate(genes).robot),
        })
    }

    /// Minus the power: 2000 steps of at most 1 + 1.
    fn fitness_bounds(&self) -> Option<FitnessBounds> {
        Some(FitnessBounds {
            min: -2.0 * STEPS as f64,
            max: 0.0,
        })
    }

    fn sensory_shape(&self) -> SensoryShape {
        match self.observation {
            Observation::Image => SensoryShape::image(IMAGE_SIDE, IMAGE_SIDE, COLOURS),
            Observation::Path => SensoryShape {
                steps: PATH_POINTS,
                channels: 3,
                layout: Layout::Interleaved,
            },
        }
    }

    /// The final position, over the whole maze (AURORA's analysis bounds).
    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(GroundTruth {
            labels: ["Final x".into(), "Final y".into()],
            bounds: [(0.0, WORLD); 2],
            view: [(0.0, WORLD); 2],
        })
    }

    /// The paper's budget (its maze figures end at generation 10 000) of 128 offspring; the
    /// designs are uniform random genotypes.
    fn budget(&self) -> Budget {
        Budget {
            generations: 10_000,
            offspring: 128,
            pretrain_design: 10_000,
            reference_design: 10_000,
        }
    }

    fn key(&self) -> String {
        "maze-hard".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::quality::Grid;

    fn map() -> &'static Map {
        Map::hard()
    }

    /// A genotype whose parameters are all 0 but the outputs' biases: both wheels then turn
    /// at 5·tanh(b) from the first step on (nn2's outputs never see the hidden layer).
    fn straight(gene: f64) -> Vec<f64> {
        let mut genes = vec![0.5; GENES];
        genes[40] = gene;
        genes[41] = gene;
        genes
    }

    #[test]
    fn the_bitmap_is_the_hard_mazes() {
        let m = map();
        let obstacles = m.obstacle.iter().filter(|&&o| o).count();
        assert_eq!(obstacles, 5216);
        // The 3-pixel border, and the wall ending at (56..60, 152) near the start (the file's
        // row 152 reads `152: 0-2 56-60 144-153 197-199`, row 153 `153: 0-2 146-154 197-199`).
        for i in 0..200 {
            for b in [0, 1, 2, 197, 198, 199] {
                assert!(m.is_obstacle(i, b) && m.is_obstacle(b, i));
            }
        }
        assert!(MAP_RLE
            .lines()
            .any(|l| l == "152: 0-2 56-60 144-153 197-199"));
        assert!((56..=60).all(|x| m.is_obstacle(x, 152)));
        assert!(!m.is_obstacle(55, 152) && !m.is_obstacle(61, 152) && !m.is_obstacle(58, 153));
        assert!(!m.collides(20, 150), "the start is free");
        assert!(Map::parse("3: 5-4").is_err() && Map::parse("200: 1-2").is_err());
    }

    #[test]
    fn pixels_round_as_libfastsim() {
        // 0.33333334f: 1.5 units round to pixel 1 (0.5 away from zero), 1.49 to 0; pixel i
        // starts at 3i exactly.
        assert_eq!(
            (to_pixel(1.5), to_pixel(1.49), to_pixel(-40.0)),
            (1, 0, -13)
        );
        assert_eq!(
            (to_pixel(450.0), to_pixel(580.5), to_pixel(580.49)),
            (150, 194, 193)
        );
        assert!((0..200).all(|i| to_world(i) == 3.0 * i as f32));
    }

    #[test]
    fn lasers_read_the_distances_worked_out_on_the_bitmap() {
        // At (60, 450) facing −x (θ = π): the 0° laser runs left along row 150 from pixel 20
        // to its end at round((60 − 100)/3) = −13 and first meets the border's column 2, whose
        // corner is at x = 6: 60 − 6 = 54. The +45° laser (heading 5π/4, up-left) goes from
        // (20, 150) towards (−4, 126), a 45° line: every step moves both X and Y, with err +
        // prev = 2·aY, so both side cells are checked too; the first blocked cell is (2, 133)
        // beside (2, 132), met at the step onto (2, 132): √(54² + (450 − 396)²) = 76.3675.
        // The −45° laser (down-left) is its mirror, (2, 168): the same distance.
        let mut r = Robot::at(60.0, 450.0, PI as f32);
        r.read_lasers(map());
        assert_eq!(map().ray((20, 150), (-13, 150)), Some((2, 150)));
        assert_eq!(map().ray((20, 150), (-4, 126)), Some((2, 132)));
        assert_eq!(map().ray((20, 150), (-4, 174)), Some((2, 168)));
        assert_eq!(r.lasers[1], 54.0);
        let diagonal = (2.0f32 * 54.0 * 54.0).sqrt();
        assert_eq!(r.lasers[0], diagonal);
        assert_eq!(r.lasers[2], diagonal);
        // Facing +y down column 20 the 0° laser ends at row round(550/3) = 183 before the
        // floor (row 197): no hit, −1.
        let mut r = Robot::at(60.0, 450.0, FRAC_PI_2 as f32);
        r.read_lasers(map());
        assert_eq!(r.lasers[1], -1.0);
        // A ray of length 0 never hits, even from a wall.
        assert_eq!(map().ray((1, 1), (1, 1)), None);
    }

    #[test]
    fn a_shallow_ray_checks_the_side_cell_of_each_diagonal_step() {
        // From (10, 10) towards (4, 9): X-major (aX = 6, aY = 1), err starts at 6. Steps:
        // X=9 err 8 > 12? no; X=8 err 10; X=7 err 12; X=6 err 14 > 12: Y=9, err 2, err+prev
        // = 14 > 12, so the side cell (X − sX, Y) = (7, 9) is checked as well as (6, 9).
        // The other side cell, (X, Y − sY) = (6, 10), is not checked.
        let m = Map::parse("10: 6-6\n").unwrap();
        assert_eq!(m.ray((10, 10), (4, 9)), None);
        let m = Map::parse("9: 7-7\n").unwrap();
        assert_eq!(m.ray((10, 10), (4, 9)), Some((6, 9)));
    }

    #[test]
    fn skipping_by_clearance_changes_no_ray() {
        // The clearance is the Chebyshev distance to the nearest obstacle or outside pixel,
        // checked by brute force on every pixel.
        let m = map();
        let obstacles: Vec<(i32, i32)> = (0..PIXELS * PIXELS)
            .filter(|&p| m.obstacle[p])
            .map(|p| ((p % PIXELS) as i32, (p / PIXELS) as i32))
            .collect();
        for p in 0..PIXELS * PIXELS {
            let (x, y) = ((p % PIXELS) as i32, (p / PIXELS) as i32);
            let edge = (x + 1).min(y + 1).min(200 - x).min(200 - y);
            let nearest = obstacles
                .iter()
                .map(|&(a, b)| (a - x).abs().max((b - y).abs()))
                .fold(edge, i32::min);
            assert_eq!(i32::from(m.clearance[p]), nearest.min(255), "({x}, {y})");
        }
        // Every ray from a free pixel (and some from walls) to every end point within 40
        // pixels, on and off the map, gives what checking every cell gives.
        let mut rays = 0;
        for from in [
            (20, 150),
            (100, 100),
            (60, 151),
            (3, 3),
            (0, 0),
            (150, 40),
            (98, 17),
        ] {
            for dx in -40..=40 {
                for dy in -40..=40 {
                    let to = (from.0 + dx, from.1 + dy);
                    assert_eq!(
                        m.ray(from, to),
                        m.trace(from, to, |_, _| 1),
                        "{from:?} {to:?}"
                    );
                    rays += 1;
                }
            }
        }
        assert_eq!(rays, 7 * 81 * 81);
    }

    #[test]
    fn moves_follow_the_differential_drive() {
        // dl = 1, dr = 3: α = 0.1, r = 1/0.1 + 10 = 20; (dx, dy) = ((cos 0.1 − 1)·20, sin 0.1·20)
        // = (−0.099917, 1.996668), rotated by θ − π/2 = 0 from θ = π/2.
        let (x, y, theta) = arc(300.0, 300.0, FRAC_PI_2 as f32, 1.0, 3.0);
        assert!((x - (300.0 - 0.099_917)).abs() < 1e-4, "{x}");
        assert!((y - 301.996_67).abs() < 1e-4, "{y}");
        assert!((f64::from(theta) - (FRAC_PI_2 + 0.1)).abs() < 1e-6);
        // Equal wheels drive straight along the heading.
        let (x, y, theta) = arc(100.0, 200.0, 0.0, 2.0, 2.0);
        assert_eq!((x, y, theta), (102.0, 200.0, 0.0));
        // Turning on the spot (dl = −dr): α = 0.5, r = −5/0.5 + 10 = 0, the centre stays.
        let (x, y, theta) = arc(100.0, 200.0, 0.0, -5.0, 5.0);
        assert_eq!((x, y), (100.0, 200.0));
        assert_eq!(theta, 0.5);
        // Headings wrap into [−π, π].
        let (_, _, theta) = arc(100.0, 200.0, 3.1, -5.0, 5.0);
        assert!((f64::from(theta) - (3.6 - 2.0 * PI)).abs() < 1e-6);
    }

    #[test]
    fn a_robot_driving_straight_stops_at_the_first_wall_the_map_shows() {
        // From (60, 450) heading π/4 the diagonal meets no wall before the floor, rows
        // 197–199 (`197: 0-199`): the wall at columns 56–60 ends at row 152, and the robot
        // passes column 56 near row 186. A centre in row 194 reaches row 197 (radius 3), so
        // centres must stay below y = 193.5·3 = 580.5. At 5·tanh(5) = 4.99955 units a step
        // (3.53522 in y) the last such position is after 36 steps, y = 450 + 36·3.53522 =
        // 577.27 (row 192); the 37th would land at 580.81 (row 194), and every later move
        // collides and is undone.
        let rollout = simulate(&straight(1.0));
        let r = rollout.robot;
        let step = 5.0 * 5f64.tanh() * std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            (f64::from(r.y) - (450.0 + 36.0 * step)).abs() < 5e-3,
            "{r:?}"
        );
        assert!(
            (f64::from(r.x) - (60.0 + 36.0 * step)).abs() < 5e-3,
            "{r:?}"
        );
        assert_eq!(r.pixel().1, 192);
        assert!(to_pixel((f64::from(r.y) + step) as f32) >= 194);
        // The floor is at bearing +π/4 from the heading: the right bumper.
        assert!(r.right_bumper && !r.left_bumper);
        // Both outputs at tanh(5) for all 2000 steps: 3999.27, summed in f32 as the original
        // does, whose 2000 roundings (half an ulp each, at most 2⁻¹³ below 4096) can move it
        // by 0.25 at most.
        let per_step = 2.0 * f64::from(5f64.tanh() as f32).powi(2);
        assert!((f64::from(rollout.power) - 2000.0 * per_step).abs() < 0.25);
        // The path records the pose before the moves of steps 9, 19, …: after 9 moves first.
        assert_eq!(rollout.path.len(), 200);
        assert!((f64::from(rollout.path[0][1]) - (450.0 + 9.0 * step)).abs() < 1e-3);
        assert_eq!(rollout.path[199][..2], [r.x, r.y]);
    }

    #[test]
    fn the_outputs_lag_the_hidden_layer_by_one_step() {
        // Hidden 0 is driven to tanh(b) = tanh(5) by its bias; it feeds output 0 with weight
        // 5 (gene 1.0). Step 0: o₀ = tanh(0 + b) with b = 0 (gene 0.5) since h₋₁ = 0; step 1:
        // o₀ = tanh(5·5·tanh(5)) = 1.
        let mut genes = vec![0.5; GENES];
        genes[42] = 1.0; // hidden 0's bias: 5
        genes[25] = 1.0; // hidden 0 → output 0: 5
        let mut c = Controller::new(&genes);
        let input = [100.0, 100.0, 100.0, 0.0, 0.0];
        assert_eq!(c.step(&input), [0.0, 0.0]);
        assert_eq!(c.step(&input), [1.0, 0.0]);
        // The input neurons' biases (genes 35–39) change nothing.
        let mut other = genes.clone();
        other[35..40].fill(0.9);
        let a = simulate(&genes);
        assert_eq!(a, simulate(&other));
    }

    #[test]
    fn the_reachable_cells_of_the_40_by_40_grid() {
        // Robot centres that touch no obstacle, and those connected to the start (a move
        // shifts the centre by at most 2 pixels, and every wall dilated by the radius is 7
        // pixels thick, so 8-connected pixels are the reachable ones). A pixel holds the world
        // positions within 1.5 of 3·its index, so its cells are those its 3 × 3 square meets.
        let m = map();
        let free = |x: i32, y: i32| !m.collides(x, y);
        let mut seen = vec![false; PIXELS * PIXELS];
        let mut queue = vec![(20, 150)];
        seen[150 * PIXELS + 20] = true;
        while let Some((x, y)) = queue.pop() {
            for (dx, dy) in [
                (-1, -1),
                (-1, 0),
                (-1, 1),
                (0, -1),
                (0, 1),
                (1, -1),
                (1, 0),
                (1, 1),
            ] {
                let (a, b) = (x + dx, y + dy);
                if free(a, b) && !seen[b as usize * PIXELS + a as usize] {
                    seen[b as usize * PIXELS + a as usize] = true;
                    queue.push((a, b));
                }
            }
        }
        let all_free = (0..PIXELS * PIXELS)
            .filter(|p| free((p % PIXELS) as i32, (p / PIXELS) as i32))
            .count();
        let reachable = seen.iter().filter(|&&s| s).count();
        assert_eq!((all_free, reachable), (29353, 29353));
        let grid = Grid {
            bounds: [(0.0, WORLD); 2],
            cells: 40,
        };
        let mut cells = std::collections::BTreeSet::new();
        let mut centre_cells = std::collections::BTreeSet::new();
        for p in (0..PIXELS * PIXELS).filter(|&p| seen[p]) {
            let (x, y) = (3.0 * (p % PIXELS) as f64, 3.0 * (p / PIXELS) as f64);
            centre_cells.insert(grid.index(&[x, y]));
            for (a, b) in [(-1.5, -1.5), (-1.5, 1.499), (1.499, -1.5), (1.499, 1.499)] {
                cells.insert(grid.index(&[x + a, y + b]));
            }
        }
        // 1351 of 1600 = 0.844 (the paper's ceiling); counting only the pixels' centres
        // would miss the cells a pixel straddles at every fifth pixel: 1325.
        assert_eq!((cells.len(), centre_cells.len()), (1351, 1325));
    }

    #[test]
    fn the_rendering_is_libfastsims_drawing() {
        let robot = Robot::at(60.0, 450.0, 0.0);
        let picture = render(map(), &robot);
        let at = |x: i32, y: i32| picture[y as usize * PIXELS + x as usize];
        // The disc: rows 0, ±1 span −3..3, rows ±2 span −2..2, rows ±3 span −1..1.
        for (dy, span) in [(0, 3), (1, 3), (2, 2), (3, 1)] {
            for s in [-1, 1] {
                assert_ne!(at(20 + span + 1, 150 + s * dy), BODY);
                assert_ne!(at(20 - span - 1, 150 + s * dy), BODY);
            }
        }
        // The ring's 16 pixels, and the heading line from the centre to (⌊3 + 20⌋, 150), over
        // the ring's (3, 0).
        let ring = [(0, 3), (0, -3), (-3, 0), (1, 3), (-1, 3), (1, -3), (-1, -3)];
        let ring2 = [
            (3, 1),
            (3, -1),
            (-3, 1),
            (-3, -1),
            (2, 2),
            (-2, 2),
            (2, -2),
            (-2, -2),
        ];
        for (dx, dy) in ring.iter().chain(&ring2) {
            assert_eq!(at(20 + dx, 150 + dy), RING, "{dx} {dy}");
        }
        for dx in 0..=3 {
            assert_eq!(at(20 + dx, 150), HEADING);
        }
        assert_eq!((at(19, 150), at(20, 151), at(21, 149)), (BODY, BODY, BODY));
        assert_eq!(
            (at(24, 150), at(20, 154), at(0, 0), at(10, 10)),
            (FREE, FREE, WALL, FREE)
        );
        let painted = picture.iter().filter(|&&c| c != FREE && c != WALL).count();
        assert_eq!(painted, 37);
        // The 4 × 4 block at x 20–23, y 148–151 holds 8 body, 3 ring (2,−2), (3,−1), (3,1),
        // 4 heading and 1 free pixel (23, 148): red (8·127 + 3·255 + 255)/4080 = 2036/4080,
        // green (8·127 + 255 + 4·255)/4080 = 2291/4080, blue (8·127 + 255)/4080 = 1271/4080.
        let image = pool(&picture);
        let plane = IMAGE_SIDE * IMAGE_SIDE;
        let block = 37 * IMAGE_SIDE + 5;
        assert_eq!(image[block], 2036.0 / 4080.0);
        assert_eq!(image[plane + block], 2291.0 / 4080.0);
        assert_eq!(image[2 * plane + block], 1271.0 / 4080.0);
        // The corner block holds 15 border pixels and the free (3, 3); free space is 1.
        assert_eq!((image[0], image[10 * IMAGE_SIDE + 10]), (1.0 / 16.0, 1.0));
    }

    #[test]
    fn a_heading_line_that_ends_upward_is_truncated_towards_zero() {
        // θ = −π/2 (up): (⌊3·cos + 20⌋, ⌊3·sin + 150⌋) = (⌊20.0000⌋, ⌊147⌋) = (20, 147).
        let picture = render(map(), &Robot::at(60.0, 450.0, -FRAC_PI_2 as f32));
        let at = |x: i32, y: i32| picture[y as usize * PIXELS + x as usize];
        for y in 147..=150 {
            assert_eq!(at(20, y), HEADING);
        }
        assert_eq!(at(23, 150), RING);
        // θ = −3π/4 (up-left): (⌊20 − 2.1213⌋, ⌊150 − 2.1213⌋) = (17, 147), a pixel outside
        // the disc (rows ±3 span −1..1), so the line paints one pixel more: 38.
        let picture = render(map(), &Robot::at(60.0, 450.0, (-0.75 * PI) as f32));
        let at = |x: i32, y: i32| picture[y as usize * PIXELS + x as usize];
        for d in 0..=3 {
            assert_eq!(at(20 - d, 150 - d), HEADING);
        }
        let painted = picture.iter().filter(|&&c| c != FREE && c != WALL).count();
        assert_eq!(painted, 38);
    }

    #[test]
    fn evaluations_carry_the_image_or_the_path() {
        let genes = straight(0.8);
        let image = Maze::default().evaluate(&genes).unwrap();
        assert_eq!(image.sensory.len(), Maze::default().sensory_shape().len());
        assert_eq!(image.sensory.len(), 7500);
        let path = Maze {
            observation: Observation::Path,
        };
        let e = path.evaluate(&genes).unwrap();
        assert_eq!(e.sensory.len(), 600);
        let rollout = simulate(&genes);
        assert_eq!(e.sensory[3..6], rollout.path[1].map(f64::from));
        assert_eq!(
            e.ground_truth,
            [rollout.robot.x, rollout.robot.y].map(f64::from)
        );
        assert_eq!(e.fitness, Some(-f64::from(rollout.power)));
    }

    #[test]
    fn tanh_is_one_beyond_the_saturation_point() {
        // Every float from 10 to 64, then powers of two and infinity, on both sides.
        let mut p = SATURATED;
        while p < 64.0 {
            for v in [p, -p] {
                assert_eq!(tanh(v), f64::from(v).tanh() as f32, "{v}");
            }
            p = p.next_up();
        }
        for v in (6..128)
            .map(|e| 2f32.powi(e))
            .chain([f32::MAX, f32::INFINITY])
        {
            assert_eq!(f64::from(v).tanh() as f32, 1.0);
            assert_eq!(f64::from(-v).tanh() as f32, -1.0);
        }
        // Below it, the library's value (9 is not yet 1).
        assert!(tanh(9.0) < 1.0 && tanh(-9.0) > -1.0);
        assert!(tanh(f32::NAN).is_nan());
    }

    #[test]
    fn memoised_moves_and_readings_are_the_library_calls() {
        // A memo carried from move to move gives what a fresh one does, on poses that repeat
        // (a steady turn, a straight run) and on poses that do not.
        let mut memo = Memo::default();
        let mut carried = Robot::start();
        let mut fresh = Robot::start();
        let wheels = [
            (5.0, 5.0),
            (-5.0, 5.0),
            (-5.0, 5.0),
            (4.9, 5.0),
            (5.0, 5.0),
            (1.0, -3.0),
        ];
        for &(dl, dr) in wheels.iter().cycle().take(300) {
            carried.drive_with(map(), dl, dr, &mut memo);
            fresh.drive(map(), dl, dr);
            assert_eq!(carried, fresh);
            assert_eq!(
                carried.lasers.map(f32::to_bits),
                fresh.lasers.map(f32::to_bits)
            );
        }
    }

    #[test]
    fn the_top_view_pools_only_around_the_robot_as_the_whole_picture_would() {
        // Every reachable centre pixel (corners of blocks, walls and the map's edge among
        // them) at eight headings, against pooling the whole rendered picture.
        let m = map();
        let mut drawn = 0;
        for y in 0..PIXELS as i32 {
            for x in 0..PIXELS as i32 {
                if m.collides(x, y) || (x + 2 * y) % 7 != 0 {
                    continue;
                }
                for h in 0..8 {
                    let theta = (f64::from(h) * PI / 4.0 - PI) as f32;
                    let robot = Robot::at(to_world(x), to_world(y), theta);
                    let whole = pool(&render(m, &robot));
                    assert_eq!(top_view(m, &robot), whole, "{x} {y} {theta}");
                    drawn += usize::from(whole != m.pooled);
                }
            }
        }
        assert!(drawn > 1000, "{drawn}");
    }

    #[test]
    fn the_shortcut_past_a_fixed_point_changes_no_episode() {
        // Every step stepped against the shortcut, on random controllers and on the straight
        // driver, which presses into the floor from step 37 on with both outputs at tanh(5)
        // (a fixed point once its hidden layer and bumpers settle).
        let task = Maze::default();
        let mut genotypes = task.design(300, 5);
        genotypes.extend([straight(1.0), straight(0.0), straight(0.9)]);
        let mut shortcuts = 0;
        for g in &genotypes {
            let (fast, at) = episode(g, true);
            let (slow, never) = episode(g, false);
            assert_eq!(never, None);
            assert_eq!(fast, slow, "{g:?}");
            assert_eq!(fast.power.to_bits(), slow.power.to_bits());
            shortcuts += usize::from(at.is_some());
        }
        // The straight driver's fixed point: it stops moving at step 37 and its state repeats
        // within a few steps of that.
        let at = episode(&straight(1.0), true).1.expect("a fixed point");
        assert!((37..60).contains(&at), "{at}");
        // The test means something: many random controllers reach one too.
        assert!(shortcuts > 30, "{shortcuts} of {}", genotypes.len());
    }

    #[test]
    fn random_controllers_stay_in_the_maze_and_in_the_fitness_bounds() {
        let task = Maze::default();
        let bounds = task.fitness_bounds().unwrap();
        let m = map();
        for g in task.design(200, 11) {
            let r = simulate(&g);
            let (x, y) = r.robot.pixel();
            assert!(!m.collides(x, y), "{:?}", r.robot);
            assert!(bounds.contains(-f64::from(r.power)));
            assert!(r
                .robot
                .lasers
                .iter()
                .all(|&d| d == -1.0 || (0.0..=110.0).contains(&d)));
        }
    }
}
