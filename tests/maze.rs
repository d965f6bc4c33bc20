//! The hard maze through the binary: hand-coded runs repeat across thread counts and stay
//! inside the maze and the fitness bounds, the figures tile members' camera views, the
//! learned variants read the image or the path, and bad settings are named.

use std::path::Path;

use aurora::task::maze::{Maze, BODY, HEADING, RING};
use aurora::task::Task;

mod common;
use common::{read, refused_run, run_ok};

/// A short maze run with a small reference, plus `extra` arguments.
fn maze(dir: &Path, extra: &[&str]) {
    let mut args = vec![
        "run",
        "--task",
        "maze",
        "--generations",
        "4",
        "--offspring",
        "16",
        "--set",
        "reference_grid=200",
        "--set",
        "initial_population=32",
        "--out",
        dir.to_str().unwrap(),
        "-q",
    ];
    args.extend(extra);
    run_ok(&args);
}

/// The rows of `archive.csv` as numbers.
fn rows(dir: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = read(dir, "archive.csv");
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

#[test]
fn hand_coded_maze_runs_repeat_exactly_and_stay_in_the_maze() {
    let t = tempfile::tempdir().unwrap();
    let (one, two) = (t.path().join("one"), t.path().join("two"));
    let csc = [
        "--variant",
        "handcoded",
        "--preset",
        "aurora-csc",
        "--threshold",
        "3",
    ];
    maze(&one, &[&csc[..], &["--threads", "1"]].concat());
    maze(&two, &[&csc[..], &["--threads", "2"]].concat());
    assert_eq!(read(&one, "archive.csv"), read(&two, "archive.csv"));
    let config = read(&one, "config.toml");
    assert!(
        config.contains("task = \"maze\"") && config.contains("[maze]"),
        "{config}"
    );
    assert!(config.contains("observation = \"image\"") && config.contains("use_fitness = true"));
    // 47 genes in [0, 1], the final position inside the 600 × 600 maze (and not in the
    // 3-pixel border), the fitness −Σ(o₀² + o₁²) in [−4000, 0].
    let (header, rows) = rows(&one);
    assert_eq!(header[46..49].join(","), "g46,gt0,gt1");
    assert_eq!(header.last().unwrap(), "fitness");
    assert!(!rows.is_empty());
    for r in &rows {
        assert!(r[..47].iter().all(|g| (0.0..=1.0).contains(g)));
        assert!(
            (10.5..589.5).contains(&r[47]) && (10.5..589.5).contains(&r[48]),
            "{r:?}"
        );
        let f = *r.last().unwrap();
        assert!((-4000.0..=0.0).contains(&f), "{f}");
    }
    // The 40 × 40 grid metrics of the paper are recorded.
    let metrics = read(&one, "metrics.csv");
    assert!(metrics
        .lines()
        .next()
        .unwrap()
        .contains("grid_mean_fitness"));
}

#[test]
fn the_figures_tile_members_camera_views() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("run");
    maze(&dir, &["--variant", "handcoded"]);
    let png = dir.join("figures").join("members-final.png");
    let file = std::fs::File::open(&png).unwrap();
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut pixels = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut pixels).unwrap();
    // 5 × 5 tiles of 200 × 200 with 4-pixel gaps.
    assert_eq!((frame.width, frame.height), (1016, 1016));
    let at = |x: usize, y: usize| {
        let i = (y * 1016 + x) * 3;
        [pixels[i], pixels[i + 1], pixels[i + 2]]
    };
    // Every drawn tile is some member's view, whose robot is 37 painted pixels (the disc's
    // 7 + 7 + 7 + 5 + 5 + 3 + 3, ring and heading line drawn over it), 38 when the heading
    // line ends outside the disc.
    let task = Maze::default();
    let views: Vec<_> = rows(&dir)
        .1
        .iter()
        .map(|r| task.view(&r[..47]).unwrap().rgb)
        .collect();
    let mut tiles = 0;
    for (tx, ty) in (0..5).flat_map(|a| (0..5).map(move |b| (a, b))) {
        let (left, top) = (tx * 204, ty * 204);
        if at(left, top) != [0, 0, 0] {
            continue; // an empty cell (blank), not the maze's black corner
        }
        let tile: Vec<[u8; 3]> = (0..200)
            .flat_map(|y| (0..200).map(move |x| (x, y)))
            .map(|(x, y)| at(left + x, top + y))
            .collect();
        let painted = tile
            .iter()
            .filter(|c| [BODY, RING, HEADING].contains(c))
            .count();
        assert!(painted == 37 || painted == 38, "{painted}");
        assert!(
            views.contains(&tile),
            "tile ({tx}, {ty}) is no member's view"
        );
        tiles += 1;
    }
    assert!(tiles > 0);
    assert!(read(&dir.join("figures"), "index.txt").contains("members-final.png"));
}

#[test]
fn learned_variants_read_the_image_or_the_path() {
    let t = tempfile::tempdir().unwrap();
    // The image through the MLP autoencoder; the path, 200 steps of (x, y, θ), through a
    // sequence encoder.
    for (observation, encoder) in [("image", "mlp"), ("path", "seq2seq")] {
        let dir = t.path().join(observation);
        let set = format!("maze.observation={observation}");
        maze(
            &dir,
            &[
                "--variant",
                "incremental",
                "--encoder",
                encoder,
                "--set",
                &set,
                "--set",
                "training.epochs=3",
                "--set",
                "network.hidden=8",
            ],
        );
        let (header, rows) = rows(&dir);
        assert!(header.contains(&"bd1".to_string()) && !rows.is_empty());
        assert!(read(&dir, "config.toml").contains(&format!("observation = \"{observation}\"")));
    }
}

/// The paper's AURORA: `--preset aurora-csc` on the maze learns with `cnn` (the image
/// standardised and resized to 32 × 32) and its Adam training, and repeats across thread
/// counts to the bit.
#[test]
fn the_papers_cnn_learns_from_the_image_and_repeats_across_thread_counts() {
    let t = tempfile::tempdir().unwrap();
    let (one, two) = (t.path().join("one"), t.path().join("two"));
    let paper = [
        "--variant",
        "incremental",
        "--preset",
        "aurora-csc",
        "--set",
        "training.epochs=6",
    ];
    maze(&one, &[&paper[..], &["--threads", "1"]].concat());
    maze(&two, &[&paper[..], &["--threads", "2"]].concat());
    for file in ["archive.csv", "model-1.json", "training-1.csv"] {
        assert_eq!(read(&one, file), read(&two, file), "{file}");
    }
    let config = read(&one, "config.toml");
    assert!(
        config.contains("encoder = \"cnn\"") && config.contains("procedure = \"aurora-csc\""),
        "{config}"
    );
    // Trained at generation 1 on the 64 first members (train and validation both, at most
    // 500), one row per Adam step at 10⁻³.
    let training = read(&one, "training-1.csv");
    let steps: Vec<&str> = training.lines().skip(1).collect();
    assert!((1..=6).contains(&steps.len()), "{training}");
    assert!(steps.iter().all(|l| l.contains(",0.001,")), "{training}");
    // The model keeps each value's standardisation of the 50 × 50 × 3 image.
    let model: serde_json::Value = serde_json::from_str(&read(&one, "model-1.json")).unwrap();
    let z = &model["scaler"]["standardised"];
    assert_eq!(z["mean"].as_array().unwrap().len(), 7500);
    assert_eq!(model["shape"]["latent"], 10);
    let (header, rows) = rows(&one);
    assert!(header.contains(&"bd9".to_string()) && !rows.is_empty());
}

#[test]
fn bad_maze_settings_are_named() {
    refused_run(
        &["--task", "maze", "--set", "maze.observation=pixels"],
        "maze.observation",
    );
    // The path is no image.
    refused_run(
        &[
            "--task",
            "maze",
            "--variant",
            "incremental",
            "--encoder",
            "cnn",
            "--set",
            "maze.observation=path",
        ],
        "the `cnn` encoder reads RGB images",
    );
}
