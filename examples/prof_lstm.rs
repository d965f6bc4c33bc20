use aurora::descriptor::Variant;
use aurora::encoder::model::Model;
use aurora::encoder::train::{train, Procedure, TrainingConfig};
use aurora::encoder::{EncoderKind, Shape};
use aurora::experiment::config::{Config, Preset};
use aurora::task::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
fn main() {
    let kind = match std::env::args().nth(1).as_deref() {
        Some("gru") => EncoderKind::Gru,
        Some("seq2seq") => EncoderKind::Seq2seq,
        _ => EncoderKind::Lstm,
    };
    let n: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1000);
    let epochs: u64 = std::env::args()
        .nth(3)
        .map(|s| s.parse().unwrap())
        .unwrap_or(2);
    let threads: usize = std::env::args()
        .nth(4)
        .map(|s| s.parse().unwrap())
        .unwrap_or(2);
    let task = Config::preset(Preset::Thesis, Variant::Handcoded).ballistic;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let trajectories: Vec<Vec<f64>> = std::iter::repeat_with(|| {
        let genes = [
            rng.random_range(0.001..0.999),
            rng.random_range(0.001..0.999),
        ];
        task.evaluate(&genes)
    })
    .flatten()
    .take(n)
    .map(|e| e.sensory)
    .collect();
    let data: Vec<&[f64]> = trajectories.iter().map(|t| t.as_slice()).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let layout = aurora::task::SensoryShape::points(aurora::task::Layout::Blocks);
    let precision = if std::env::args().nth(5).as_deref() == Some("f32") {
        aurora::encoder::Precision::F32
    } else {
        aurora::encoder::Precision::F64
    };
    let mut model = Model::initial(
        kind,
        &Shape {
            precision,
            ..Shape::default()
        },
        layout,
        &mut rng,
        data.iter().copied(),
    );
    let config = TrainingConfig {
        epochs,
        batch_size: 32,
        ..TrainingConfig::preset(Procedure::Thesis)
    };
    let t = Instant::now();
    let r = pool.install(|| train(&mut model, &data, &config, false, &mut rng));
    let s = t.elapsed().as_secs_f64();
    println!("{kind:?} {precision:?} {n} samples x {epochs} epochs, {threads} threads: {:.3} s/epoch, {:.1} us/sample; last loss {:?}; p0 {:e}", s / epochs as f64, s * 1e6 / (n as f64 * epochs as f64), r.epochs.last().map(|e| e.train_loss), model.parameters[12345]);
}
