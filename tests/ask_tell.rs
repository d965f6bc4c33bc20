//! The library core driven from outside: a test that owns its task object asks the search
//! for genotypes, evaluates them itself and tells the results back, and ends with the same
//! `archive.csv` as `aurora run` with the same configuration.

use std::sync::Arc;

use aurora::experiment::config::Config;
use aurora::experiment::output::search_archive_csv;
use aurora::search::{worker_pool, Search};
use aurora::task::Task;

mod common;
use common::{read, run_ok};

#[test]
fn ask_and_tell_with_the_callers_own_task_reproduce_aurora_run() {
    let t = tempfile::tempdir().unwrap();
    let cases: [&[&str]; 4] = [
        &["--generations", "40"],
        &[
            "--preset",
            "cully2019",
            "--variant",
            "genotype",
            "--generations",
            "20",
        ],
        &[
            "--variant",
            "incremental",
            "--generations",
            "25",
            "--epochs",
            "10",
            "--set",
            "retrain_after=[10, 20]",
        ],
        &[
            "--variant",
            "pretrained",
            "--encoder",
            "mlp",
            "--generations",
            "10",
            "--epochs",
            "5",
            "--set",
            "pretrain_grid=15",
        ],
    ];
    for (i, flags) in cases.iter().enumerate() {
        let dir = t.path().join(format!("run{i}"));
        let mut args = vec!["run", "-q", "--no-figures", "--out", dir.to_str().unwrap()];
        args.extend_from_slice(flags);
        run_ok(&args);
        let config = Config::resolve(Some(&dir.join("config.toml")), toml::Table::new()).unwrap();
        // The search gets one copy of the task; the test evaluates with its own.
        let own = config.ballistic.clone();
        let task: Arc<dyn Task> = Arc::new(config.ballistic.clone());
        let mut search = Search::new(config.search.clone(), task, worker_pool(1).unwrap()).unwrap();
        let mut generations = 0;
        while search.generation < config.generations {
            let genotypes = search.ask().unwrap();
            let evaluations = genotypes.iter().map(|g| own.evaluate(g)).collect();
            if let Some(stats) = search.tell(evaluations).unwrap() {
                assert_eq!(stats.generation, generations);
                generations += 1;
            }
        }
        let archive = search_archive_csv(&search);
        assert!(archive == read(&dir, "archive.csv"), "case {flags:?}");
    }
}
