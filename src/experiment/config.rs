//! The run configuration: one struct, two presets as values of it, and the layering
//! preset < config file < flags.
//!
//! A resolved configuration is written to every run directory as `config.toml`; feeding it
//! back with `--config` repeats the run exactly, because every setting is in it.

use std::path::Path;

use serde::{Deserialize, Serialize};

use std::sync::Arc;

use crate::descriptor::Variant;
use crate::encoder::EncoderKind;
use crate::files::one_line;
use crate::metrics::reference::ReferenceSpec;
pub use crate::search::settings::Preset;
use crate::search::Settings;
use crate::task::air_hockey::AirHockey;
use crate::task::ballistic::{Ballistic, DeadThrows};
use crate::task::maze::Maze;
use crate::task::Task;
pub use crate::task::TaskName;
use crate::UsageError;

/// Everything that determines a run's results: the task, the search's settings (at the top
/// level of `config.toml`), the budget and the reference distribution. Field docs give units
/// and meaning; the presets give the defaults.
///
/// Unknown keys are refused by [`Config::resolve_tables`] (serde cannot deny them through a
/// flattened struct).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// The task.
    pub task: TaskName,
    /// The preset the defaults came from (recorded; changing it here changes nothing else).
    pub preset: Preset,
    /// What the search reads.
    #[serde(flatten)]
    pub search: Settings,
    /// Number of generations.
    pub generations: u64,
    /// Size of the reference distribution's genotype design, as for `pretrain_grid`.
    pub reference_grid: usize,
    /// Threshold l of the reference distribution's archive.
    pub reference_threshold: f64,
    /// Seed of the reference distribution's shuffle.
    pub reference_seed: u64,
    /// The ballistic task's gene mapping (spec section 1).
    pub ballistic: Ballistic,
    /// The air-hockey task's simulation settings (spec section 10).
    #[serde(default)]
    pub air_hockey: AirHockey,
    /// The maze task's settings: present for the maze only, so that the other tasks'
    /// `config.toml` stays as it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maze: Option<Maze>,
}

/// The default encoder of a built-in task under a preset: the maze's is the paper's `cnn`
/// under `aurora-csc` and `mlp` under the others (as before `cnn` existed).
fn default_encoder(task: TaskName, preset: Preset) -> EncoderKind {
    match task {
        TaskName::Ballistic => EncoderKind::Ae,
        TaskName::AirHockey => EncoderKind::Mlp,
        TaskName::Maze if preset == Preset::AuroraCsc => EncoderKind::Cnn,
        TaskName::Maze => EncoderKind::Mlp,
    }
}

impl Config {
    /// The defaults of a preset for a variant on the ballistic task with its default
    /// encoder.
    pub fn preset(preset: Preset, variant: Variant) -> Self {
        Self::defaults(preset, TaskName::Ballistic, variant, None)
    }

    /// The defaults of a preset for a task, a variant and (for a learned variant) an
    /// encoder, the task's default when `None`. The budget and the design sizes are the
    /// task's own ([`Task::budget`]).
    pub fn defaults(
        preset: Preset,
        task: TaskName,
        variant: Variant,
        encoder: Option<EncoderKind>,
    ) -> Self {
        let encoder = variant
            .is_learned()
            .then(|| encoder.unwrap_or(default_encoder(task, preset)));
        let budget = task.with_defaults().budget();
        let mut search = Settings::defaults(preset, variant, encoder, &budget);
        // The paper's runs all use their task's fitness (`HAS_FIT`).
        search.use_fitness =
            preset == Preset::AuroraCsc && task.with_defaults().fitness_bounds().is_some();
        Self {
            task,
            preset,
            search,
            generations: budget.generations,
            reference_grid: budget.reference_design,
            reference_threshold: 0.01,
            reference_seed: 0,
            ballistic: match preset {
                Preset::Thesis => Ballistic::thesis(),
                Preset::Cully2019 | Preset::AuroraCsc => Ballistic::cully2019(),
                Preset::ThesisCode => Ballistic {
                    dead_throws: DeadThrows::Kept,
                    ..Ballistic::thesis()
                },
            },
            air_hockey: AirHockey::default(),
            maze: (task == TaskName::Maze).then(Maze::default),
        }
    }

    /// Reads a configuration from TOML text (a run's `config.toml`).
    pub fn parse(text: &str) -> Result<Self, UsageError> {
        let table = text.parse::<toml::Table>().map_err(|e| {
            UsageError(format!(
                "config is not valid TOML: {}",
                one_line(e.message())
            ))
        })?;
        Self::resolve_tables(table, toml::Table::new())
    }

    /// Resolves the configuration: the preset's defaults (for the chosen variant), then the
    /// file, then `flags` (a table of top-level keys, as a file would hold them).
    pub fn resolve(file: Option<&Path>, flags: toml::Table) -> Result<Self, UsageError> {
        let file_table = match file {
            Some(path) => read_table(path)?,
            None => toml::Table::new(),
        };
        Self::resolve_tables(file_table, flags)
    }

    /// [`Config::resolve`] from tables already read.
    pub fn resolve_tables(file_table: toml::Table, flags: toml::Table) -> Result<Self, UsageError> {
        let config = Self::resolve_settings(file_table, flags)?;
        config.check_task()?;
        Ok(config)
    }

    /// [`Config::resolve_tables`] for settings that will search another task than the
    /// configuration's (a caller's own, from Python): every check but those of the task the
    /// settings serve, which [`crate::search::Search::new`] makes.
    pub fn resolve_settings(
        file_table: toml::Table,
        flags: toml::Table,
    ) -> Result<Self, UsageError> {
        let pick = |key: &str| flags.get(key).or_else(|| file_table.get(key)).cloned();
        let preset: Preset = match pick("preset") {
            Some(v) => parse_value("preset", v)?,
            None => Preset::Thesis,
        };
        let variant: Variant = match pick("variant") {
            Some(v) => parse_value("variant", v)?,
            None => Variant::Handcoded,
        };
        let task: TaskName = match pick("task") {
            Some(v) => parse_value("task", v)?,
            None => TaskName::Ballistic,
        };
        let encoder: Option<EncoderKind> = match pick("encoder") {
            Some(v) => Some(parse_value("encoder", v)?),
            None => None,
        };
        let defaults = toml::Table::try_from(Self::defaults(preset, task, variant, encoder))
            .expect("a config serialises to a table");
        check_keys(&defaults, &file_table, "")?;
        check_keys(&defaults, &flags, "")?;
        let mut table = defaults.clone();
        merge(&mut table, file_table.clone());
        merge(&mut table, flags.clone());
        // The presets' l = 0.01 fits their tasks' codes of the preset's latent size: an
        // incremental run of another latent size starts l from its data, unless the settings say how it starts. A
        // run's own config.toml written before initial_threshold existed (it lists every
        // search key, vat_k among them, but not this one) keeps its fixed start, so that
        // the run repeats and resumes as it was.
        let latent = table
            .get("network")
            .and_then(|n| n.get("latent"))
            .and_then(toml::Value::as_integer);
        let listed = |key: &str| flags.contains_key(key) || file_table.contains_key(key);
        let given = listed("initial_threshold") || file_table.contains_key("vat_k");
        // The preset's own latent size for this variant and encoder (aurora-csc's is 10).
        let default_latent = defaults
            .get("network")
            .and_then(|n| n.get("latent"))
            .and_then(toml::Value::as_integer);
        if variant == Variant::Incremental && !given && latent != default_latent {
            table.insert("initial_threshold".into(), "vat".into());
        }
        if written_before_precision(&file_table) && !names_precision(&flags) {
            insert_precision(&mut table, "f64");
        }
        // Likewise a run's own config.toml written before `reinsertion` existed (it lists
        // `rebuild_period` and `vat_k`, but not this one) re-inserts as it did then.
        if ["rebuild_period", "vat_k"]
            .iter()
            .all(|k| file_table.contains_key(*k))
            && !listed("reinsertion")
        {
            table.insert("reinsertion".into(), "plain".into());
        }
        // Counts are unsigned: name a negative one plainly rather than as a type error.
        for key in COUNT_KEYS {
            if let Some(v) = table
                .get(*key)
                .and_then(toml::Value::as_integer)
                .filter(|v| *v < 1)
            {
                return Err(UsageError(format!("{key} must be at least 1 (got {v})")));
            }
        }
        let config: Self = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| locate(&defaults, [&file_table, &flags], &e))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every value against its allowed range.
    pub fn validate(&self) -> Result<(), UsageError> {
        let fail = |msg: String| Err(UsageError(msg));
        let counts = [
            self.generations,
            self.search.offspring as u64,
            self.search.initial_population as u64,
            self.search.initial_batches as u64,
            self.search.novelty_neighbours as u64,
            self.search.csc_period,
        ];
        for (name, v) in COUNT_KEYS.iter().zip(counts) {
            if v < 1 {
                return fail(format!("{name} must be at least 1 (got {v})"));
            }
        }
        if !(self.search.threshold > 0.0 && self.search.threshold.is_finite()) {
            return fail(format!(
                "threshold must be a number > 0 (got {})",
                self.search.threshold
            ));
        }
        if !(0.0..1.0).contains(&self.search.epsilon) {
            return fail(format!(
                "epsilon must be in [0, 1) (got {})",
                self.search.epsilon
            ));
        }
        if !(self.search.vat_k > 0.0 && self.search.vat_k.is_finite()) {
            return fail(format!(
                "vat_k must be a number > 0 (got {})",
                self.search.vat_k
            ));
        }
        if !(self.search.csc_alpha >= 0.0 && self.search.csc_alpha.is_finite()) {
            return fail(format!(
                "csc_alpha must be a number ≥ 0 (got {})",
                self.search.csc_alpha
            ));
        }
        let csc = self.search.threshold_rule == crate::archive::threshold::ThresholdRule::Csc;
        if csc && self.search.csc_alpha * self.search.csc_target as f64 >= 1.0 {
            return fail(format!(
                "csc_alpha × csc_target must be below 1 (got {} × {}), or a container-size step from a small archive makes the threshold 0 or negative; lower csc_alpha",
                self.search.csc_alpha, self.search.csc_target
            ));
        }
        if !(self.search.mutation_eta >= 0.0 && self.search.mutation_eta.is_finite()) {
            return fail(format!(
                "mutation_eta must be a number ≥ 0 (got {})",
                self.search.mutation_eta
            ));
        }
        if !(self.search.mutation_rate > 0.0 && self.search.mutation_rate <= 1.0) {
            return fail(format!(
                "mutation_rate must be in (0, 1] (got {})",
                self.search.mutation_rate
            ));
        }
        if self.search.retrain_after.windows(2).any(|w| w[0] >= w[1]) {
            return fail("retrain_after must be strictly increasing".into());
        }
        if self.search.variant.is_learned() != self.search.encoder.is_some() {
            return fail(match self.search.encoder {
                Some(_) => format!(
                    "encoder is set but variant `{}` has no encoder; remove it or choose the variant incremental or pretrained",
                    crate::files::enum_name(&self.search.variant)
                ),
                None => "a learned variant needs an encoder (ae, mlp, lstm, gru, seq2seq or lstm-thesis-code)".into(),
            });
        }
        if let Some(kind) = self.search.encoder {
            self.search.network.validate(kind).map_err(UsageError)?;
        }
        self.air_hockey.validate().map_err(UsageError)?;
        if self.search.pretrain_grid < 2 {
            return fail(format!(
                "pretrain_grid must be at least 2 (got {})",
                self.search.pretrain_grid
            ));
        }
        let t = &self.search.training;
        if t.epochs < 1 || t.batch_size < 1 || t.splits < 1 || t.early_stop_window < 1 {
            return fail("training.epochs, training.batch_size, training.splits and training.early_stop_window must be at least 1".into());
        }
        if t.max_epochs < 1 || t.check_every < 1 || t.trend_window < 2 {
            return fail("training.max_epochs and training.check_every must be at least 1, training.trend_window at least 2".into());
        }
        if !(t.learning_rate > 0.0
            && t.lr_decay > 0.0
            && t.clip_norm > 0.0
            && t.adagrad_initial > 0.0)
        {
            return fail(
                "training.learning_rate, lr_decay, clip_norm and adagrad_initial must be > 0"
                    .into(),
            );
        }
        if !(0.0..1.0).contains(&t.validation_fraction) {
            return fail(format!(
                "training.validation_fraction must be in [0, 1) (got {})",
                t.validation_fraction
            ));
        }
        if self.reference_grid < 2 {
            return fail(format!(
                "reference_grid must be at least 2 (got {})",
                self.reference_grid
            ));
        }
        if !(self.reference_threshold > 0.0 && self.reference_threshold.is_finite()) {
            return fail(format!(
                "reference_threshold must be a number > 0 (got {})",
                self.reference_threshold
            ));
        }
        let b = &self.ballistic;
        let values = [
            ("gene_min", b.gene_min),
            ("gene_max", b.gene_max),
            ("gene_offset", b.gene_offset),
            ("gene_scale", b.gene_scale),
        ];
        if let Some((key, v)) = values.iter().find(|(_, v)| !v.is_finite()) {
            return fail(format!("ballistic.{key} must be a finite number (got {v})"));
        }
        if b.gene_min >= b.gene_max {
            return fail(format!(
                "ballistic.gene_min must be below ballistic.gene_max (got [{}, {}])",
                b.gene_min, b.gene_max
            ));
        }
        b.validate().map_err(UsageError)?;
        Ok(())
    }

    /// Checks the search settings against the configured task (fitness used where it has
    /// one, and the like: [`Settings::check`]).
    pub fn check_task(&self) -> Result<(), UsageError> {
        self.search
            .check(self.task().as_ref())
            .map_err(|e| UsageError(e.to_string()))
    }

    /// The configured task.
    pub fn task(&self) -> Arc<dyn Task> {
        match self.task {
            TaskName::Ballistic => Arc::new(self.ballistic.clone()),
            TaskName::AirHockey => Arc::new(self.air_hockey.clone()),
            TaskName::Maze => Arc::new(self.maze.clone().unwrap_or_default()),
        }
    }

    pub fn reference_spec(&self) -> ReferenceSpec {
        ReferenceSpec {
            grid: self.reference_grid,
            threshold: self.reference_threshold,
            seed: self.reference_seed,
            epsilon: self.search.epsilon,
        }
    }

    /// A file-name-safe key naming the task and everything its reference depends on.
    pub fn reference_key(&self) -> String {
        let s = self.reference_spec();
        format!(
            "{}-n{}-l{}-e{}-s{}",
            self.task().key(),
            s.grid,
            s.threshold,
            s.epsilon,
            s.seed
        )
    }

    /// The configuration as the `config.toml` of a run directory.
    pub fn to_toml(&self) -> String {
        format!(
            "# aurora run configuration; `aurora run --config <this file>` repeats the run.\n{}",
            toml::to_string(self).expect("a config serialises")
        )
    }
}

/// Whether `file` is a `config.toml` written before `network.precision` existed (its
/// `[network]` table lists the sizes but no precision). Such a run computed in `f64`, the
/// only precision then, and keeps doing so now that `lstm`, `gru` and `seq2seq` default to
/// `f32`; every `config.toml` written since names its precision.
fn written_before_precision(file: &toml::Table) -> bool {
    file.get("network")
        .and_then(toml::Value::as_table)
        .is_some_and(|n| {
            ["latent", "hidden", "quantisation"]
                .iter()
                .all(|k| n.contains_key(*k))
                && !n.contains_key("precision")
        })
}

/// Whether `table` sets `network.precision`.
fn names_precision(table: &toml::Table) -> bool {
    table
        .get("network")
        .and_then(toml::Value::as_table)
        .is_some_and(|n| n.contains_key("precision"))
}

/// Sets `network.precision` in a whole configuration's table.
fn insert_precision(table: &mut toml::Table, precision: &str) {
    if let Some(network) = table.get_mut("network").and_then(toml::Value::as_table_mut) {
        network.insert("precision".into(), precision.into());
    }
}

/// Settings that count something and must be at least 1.
const COUNT_KEYS: &[&str] = &[
    "generations",
    "offspring",
    "initial_population",
    "initial_batches",
    "novelty_neighbours",
    "csc_period",
];

/// Reads a TOML settings file, naming the file and the line of a syntax error.
pub fn read_table(path: &Path) -> Result<toml::Table, UsageError> {
    read_toml_file(path, "config file")
}

/// Reads a TOML file; errors call it `what` (e.g. "sweep file") and give the line of a
/// syntax error.
pub fn read_toml_file(path: &Path, what: &str) -> Result<toml::Table, UsageError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| UsageError(format!("cannot read {what} {}: {e}", path.display())))?;
    text.parse::<toml::Table>().map_err(|e| {
        let line = e
            .span()
            .map(|s| format!(" at line {}", text[..s.start].lines().count().max(1)))
            .unwrap_or_default();
        UsageError(format!(
            "{what} {} is not valid TOML{line}: {}",
            path.display(),
            one_line(e.message())
        ))
    })
}

/// Deserialises one setting, naming it and the allowed values in the error.
fn parse_value<T: serde::de::DeserializeOwned>(key: &str, v: toml::Value) -> Result<T, UsageError> {
    v.clone()
        .try_into()
        .map_err(|e: toml::de::Error| UsageError(format!("{key}: {}", plain(&e.to_string()))))
}

/// The error of a configuration that does not deserialise, naming the setting at fault:
/// serde's `flatten` loses the path of the search settings, so each given value is tried
/// alone over the defaults until one fails.
fn locate(defaults: &toml::Table, given: [&toml::Table; 2], error: &toml::de::Error) -> UsageError {
    for (path, value) in given.into_iter().flat_map(leaves) {
        // The one value, in its tables from the innermost out.
        let mut single = value.clone();
        for key in path.iter().rev() {
            single = toml::Value::Table(toml::Table::from_iter([(key.to_string(), single)]));
        }
        let mut one = defaults.clone();
        if let toml::Value::Table(single) = single {
            merge(&mut one, single);
        }
        if let Err(e) = toml::Value::Table(one).try_into::<Config>() {
            return UsageError(format!("{}: {}", path.join("."), plain(&e.to_string())));
        }
    }
    UsageError(format!("config: {}", plain(&error.to_string())))
}

/// A deserialiser's message on one line in a user's words: "`x` is not one of …" for
/// serde's "unknown variant", and the Rust types of "expected u64" named as numbers.
fn plain(message: &str) -> String {
    let line = one_line(message);
    if let Some(rest) = line.strip_prefix("unknown variant ") {
        if let Some((value, choices)) = rest.split_once(", expected ") {
            let choices = choices.strip_prefix("one of ").unwrap_or(choices);
            return format!("{value} is not a choice here; choose {choices}");
        }
    }
    let line = line.replace("invalid type: ", "");
    let named = [
        ("expected usize", "expected a whole number of at least 0"),
        ("expected u64", "expected a whole number of at least 0"),
        ("expected u32", "expected a whole number of at least 0"),
        ("expected i64", "expected a whole number"),
        ("expected f64", "expected a number"),
        ("expected a boolean", "expected true or false"),
    ];
    named.iter().fold(line, |l, (from, to)| l.replace(from, to))
}

/// Every value of `table` that is not a table, with its path of keys.
pub(crate) fn leaves(table: &toml::Table) -> Vec<(Vec<&str>, &toml::Value)> {
    fn walk<'t>(
        table: &'t toml::Table,
        prefix: &mut Vec<&'t str>,
        out: &mut Vec<(Vec<&'t str>, &'t toml::Value)>,
    ) {
        for (key, value) in table {
            prefix.push(key);
            match value {
                toml::Value::Table(t) => walk(t, prefix, out),
                v => out.push((prefix.clone(), v)),
            }
            prefix.pop();
        }
    }
    let mut out = Vec::new();
    walk(table, &mut Vec::new(), &mut out);
    out
}

/// Refuses a key of `given` that the configuration does not have; `known` is a whole
/// configuration's table (whose only optional key is `encoder`).
fn check_keys(known: &toml::Table, given: &toml::Table, prefix: &str) -> Result<(), UsageError> {
    check_keys_under(known, known, given, prefix)
}

/// [`check_keys`] within the table `known` at `prefix` of the whole `root`, which a
/// misplaced key is looked for in.
fn check_keys_under(
    root: &toml::Table,
    known: &toml::Table,
    given: &toml::Table,
    prefix: &str,
) -> Result<(), UsageError> {
    for (key, value) in given {
        let path = dotted(prefix, key);
        match (known.get(key), value) {
            (Some(toml::Value::Table(k)), toml::Value::Table(g)) => {
                check_keys_under(root, k, g, &path)?
            }
            (Some(_), _) => {}
            (None, _) if prefix.is_empty() && key == "encoder" => {}
            (None, _) => return Err(UsageError(unknown_key(root, known, key, prefix, &path))),
        }
    }
    Ok(())
}

/// The message for `key`, unknown in the table at `prefix`: where it belongs if another
/// table has it, else the closest name if one is near (Jaro-Winkler similarity 0.8 or
/// more), then the table's names.
fn unknown_key(
    root: &toml::Table,
    known: &toml::Table,
    key: &str,
    prefix: &str,
    path: &str,
) -> String {
    let place = if prefix.is_empty() {
        "at the top level".to_string()
    } else {
        format!("in [{prefix}]")
    };
    let mut homes = Vec::new();
    find_key(root, key, "", &mut homes);
    homes.retain(|h| h != path);
    if let Some(home) = homes.first() {
        let table = home.rsplit_once('.').map_or("the top level", |(t, _)| t);
        return format!(
            "setting `{path}` is not {place}: it belongs in [{table}]; write `{home}` (with --set) or put `{key}` under [{table}] in the file"
        );
    }
    let names: Vec<&str> = known.keys().map(String::as_str).collect();
    let near = names
        .iter()
        .map(|n| (strsim::jaro_winkler(key, n), *n))
        .filter(|(score, _)| *score >= 0.8)
        .max_by(|a, b| a.0.total_cmp(&b.0));
    let hint = near.map_or(String::new(), |(_, n)| format!("did you mean `{n}`? "));
    format!(
        "unknown setting `{path}`; {hint}the settings {place} are: {}",
        names.join(", ")
    )
}

/// `key` inside the table at the dotted path `prefix` (the top level when empty).
fn dotted(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Every dotted path under `table` whose last part is `key`, tables first found first.
fn find_key(table: &toml::Table, key: &str, prefix: &str, out: &mut Vec<String>) {
    for (name, value) in table {
        let path = dotted(prefix, name);
        if name == key {
            out.push(path.clone());
        }
        if let toml::Value::Table(t) = value {
            find_key(t, key, &path, out);
        }
    }
}

/// Overlays `top` onto `base`, table by table.
pub fn merge(base: &mut toml::Table, top: toml::Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => merge(b, t),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::archive::threshold::ThresholdRule;
    use crate::archive::{Batch, Rule};
    use crate::encoder::train::Procedure;
    use crate::search::curiosity::Weights;
    use crate::search::mutation::Bounding;

    fn flags(pairs: &[(&str, toml::Value)]) -> toml::Table {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect()
    }

    /// A misspelt key gets the closest name, a misplaced one the table it belongs in.
    #[test]
    fn unknown_keys_are_pointed_to_what_was_meant() {
        let err = |f: &[(&str, toml::Value)]| {
            Config::resolve_tables(toml::Table::new(), flags(f))
                .unwrap_err()
                .0
        };
        let e = err(&[("generatons", 10.into())]);
        assert!(e.contains("did you mean `generations`?"), "{e}");
        let e = err(&[("learning_rate", 0.1.into())]);
        assert!(
            e.contains("it belongs in [training]; write `training.learning_rate`"),
            "{e}"
        );
        let mut training = toml::Table::new();
        training.insert("epochz".into(), 3.into());
        let e = err(&[("training", training.into())]);
        assert!(
            e.starts_with("unknown setting `training.epochz`; did you mean `epochs`?"),
            "{e}"
        );
        let e = err(&[("zzzz", 1.into())]);
        assert!(!e.contains("did you mean") && !e.contains("belongs"), "{e}");
    }

    /// l starts from the data for an incremental run of another latent size, unless the
    /// settings name how it starts or the file is a run's own older config.toml.
    #[test]
    fn another_latent_size_starts_l_from_the_data() {
        use crate::search::settings::InitialThreshold;
        let start = |file: toml::Table, f: &[(&str, toml::Value)]| {
            Config::resolve_tables(file, flags(f))
                .unwrap()
                .search
                .initial_threshold
        };
        let latent = |n: i64| {
            let mut network = toml::Table::new();
            network.insert("latent".into(), n.into());
            let mut t = toml::Table::new();
            t.insert("network".into(), network.into());
            t
        };
        let incremental = [("variant", "incremental".into()), ("encoder", "mlp".into())];
        assert_eq!(start(latent(3), &incremental), InitialThreshold::Vat);
        assert_eq!(start(latent(2), &incremental), InitialThreshold::Fixed);
        assert_eq!(
            start(
                latent(3),
                &[("variant", "pretrained".into()), ("encoder", "mlp".into())]
            ),
            InitialThreshold::Fixed
        );
        let named = [
            ("variant", "incremental".into()),
            ("encoder", "mlp".into()),
            ("initial_threshold", "fixed".into()),
        ];
        assert_eq!(start(latent(3), &named), InitialThreshold::Fixed);
        let mut older = latent(3);
        older.insert("vat_k".into(), 60000.0.into());
        assert_eq!(start(older, &incremental), InitialThreshold::Fixed);
    }

    #[test]
    fn presets_differ_where_the_spec_says() {
        let t = Config::preset(Preset::Thesis, Variant::Handcoded);
        let c = Config::preset(Preset::Cully2019, Variant::Handcoded);
        assert_eq!(
            (t.search.rule, c.search.rule),
            (Rule::Thesis, Rule::Cully2019)
        );
        assert_eq!(
            (t.search.batch, c.search.batch),
            (Batch::Snapshot, Batch::Sequential)
        );
        assert_eq!(
            (t.search.curiosity, c.search.curiosity),
            (Weights::Thesis, Weights::Cully2019)
        );
        assert_eq!(
            (t.search.mutation, c.search.mutation),
            (Bounding::Bounded, Bounding::Clip)
        );
        assert_eq!(
            (t.search.discard_clones, c.search.discard_clones),
            (true, false)
        );
        assert_eq!((t.search.initial_batches, c.search.initial_batches), (1, 2));
        assert_eq!(
            (t.search.retrain_after[0], t.search.train_initial),
            (50, true)
        );
        assert_eq!(
            (c.search.retrain_after[0], c.search.train_initial),
            (1, false)
        );
        assert_eq!(t.search.training.procedure, Procedure::Thesis);
        assert_eq!(c.search.training.procedure, Procedure::Cully2019);
        assert_eq!(t.search.encoder, None);
        let i = Config::preset(Preset::Thesis, Variant::Incremental);
        assert_eq!(
            (i.search.encoder, i.search.threshold_rule),
            (Some(EncoderKind::Ae), ThresholdRule::Vat)
        );
        assert_eq!(
            (c.ballistic.gene_offset, c.ballistic.gene_scale),
            (0.1, 0.8)
        );
        let code = Config::preset(Preset::ThesisCode, Variant::Genotype);
        assert_eq!(code.ballistic.dead_throws, DeadThrows::Kept);
        assert_eq!(t.ballistic.dead_throws, DeadThrows::Excluded);
        assert_eq!(
            code.search.curiosity_credit,
            crate::search::CuriosityCredit::Slot
        );
        let g = Config::preset(Preset::Thesis, Variant::Genotype);
        assert_eq!(g.search.threshold_rule, ThresholdRule::Vat);
        assert_eq!(t.search.threshold_rule, ThresholdRule::Fixed);
    }

    #[test]
    fn the_aurora_csc_preset_is_the_papers_maze_configuration() {
        // maze-spec.md §3: batch 128 after 2 × 128 random genomes, p = 0.05 and η = 10
        // clipped on [0, 1], uniform selection, CSC every generation towards 10 000 with
        // α = 5e-6, sferes2's archive (k = 15, ε = 0.1), trainings at 1, 21, 51, 91, 141,
        // 201, 271, … (44 by generation 10 000, 54 by 15 000), d = 10, fitness used.
        let m = Config::defaults(
            Preset::AuroraCsc,
            TaskName::Maze,
            Variant::Incremental,
            None,
        );
        let s = &m.search;
        assert_eq!((m.generations, s.offspring), (10_000, 128));
        assert_eq!((s.initial_population, s.initial_batches), (128, 2));
        assert_eq!(
            (s.mutation, s.mutation_rate, s.mutation_eta),
            (Bounding::Clip, 0.05, 10.0)
        );
        assert_eq!(s.selector, crate::search::selector::Selector::Uniform);
        assert_eq!((s.threshold_rule, s.csc_period), (ThresholdRule::Csc, 1));
        assert_eq!(
            (s.csc_alpha, s.csc_target, s.rebuild_period),
            (5e-6, 10_000, 10)
        );
        // Every re-insertion is the AURORA code's container update (at 0.9·l).
        assert_eq!(s.reinsertion, crate::search::Reinsertion::ContainerUpdate);
        assert_eq!(
            (s.rule, s.novelty_neighbours, s.epsilon),
            (Rule::Cully2019, 15, 0.1)
        );
        assert_eq!(s.retrain_after[..7], [1, 21, 51, 91, 141, 201, 271]);
        assert_eq!(s.retrain_after.len(), 44);
        assert_eq!(crate::search::settings::aurora_retraining(15_000).len(), 54);
        assert_eq!(
            (s.network.latent, s.metrics.grid, s.use_fitness),
            (10, 40, true)
        );
        // The paper's encoder and its PyTorch training: 100 Adam steps at 10⁻³.
        assert_eq!(s.encoder, Some(EncoderKind::Cnn));
        assert_eq!(
            (
                s.training.procedure,
                s.training.epochs,
                s.training.learning_rate
            ),
            (crate::encoder::train::Procedure::AuroraCsc, 100, 1e-3)
        );
        // Under the other presets the maze keeps `mlp`.
        let thesis = Config::defaults(Preset::Thesis, TaskName::Maze, Variant::Incremental, None);
        assert_eq!(thesis.search.encoder, Some(EncoderKind::Mlp));
        // The ballistic task has no fitness, and the `ae` network a 2-D latent.
        let b = Config::preset(Preset::AuroraCsc, Variant::Incremental);
        assert_eq!((b.search.use_fitness, b.search.network.latent), (false, 2));
        assert!(b.validate().is_ok() && b.check_task().is_ok());
    }

    #[test]
    fn flags_beat_the_file_which_beats_the_preset() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "preset = \"cully2019\"\ngenerations = 7\nseed = 3\n[ballistic]\ngene_min = 0.05\n",
        )
        .unwrap();
        let c = Config::resolve(Some(&path), flags(&[("seed", 9.into())])).unwrap();
        assert_eq!(c.preset, Preset::Cully2019);
        assert_eq!(c.search.rule, Rule::Cully2019); // from the file's preset
        assert_eq!(c.generations, 7); // file over preset
        assert_eq!(c.search.seed, 9); // flag over file
        assert_eq!(c.ballistic.gene_min, 0.05); // nested key merged
        assert_eq!(c.ballistic.gene_scale, 0.8); // its siblings kept
                                                 // A flag's preset beats the file's.
        let c = Config::resolve(Some(&path), flags(&[("preset", "thesis".into())])).unwrap();
        assert_eq!(c.search.rule, Rule::Thesis);
        // The written config resolves back to itself.
        std::fs::write(&path, c.to_toml()).unwrap();
        assert_eq!(Config::resolve(Some(&path), toml::Table::new()).unwrap(), c);
    }

    #[test]
    fn recurrent_encoders_default_to_f32_and_older_configs_keep_f64() {
        use crate::encoder::Precision;
        let text = |pairs: &str| format!("variant = \"incremental\"\n{pairs}");
        let precision = |file: &str| Config::parse(&text(file)).unwrap().search.network.precision;
        // The defaults: f32 for the recurrent encoders, f64 for the others.
        for (encoder, expected) in [
            ("lstm", Precision::F32),
            ("gru", Precision::F32),
            ("seq2seq", Precision::F32),
            ("ae", Precision::F64),
            ("mlp", Precision::F64),
            ("lstm-thesis-code", Precision::F64),
        ] {
            assert_eq!(precision(&format!("encoder = \"{encoder}\"")), expected);
        }
        // A config.toml written before the key existed: its [network] table lists the
        // sizes but no precision, and it ran in f64.
        let before =
            "encoder = \"lstm\"\n[network]\nlatent = 2\nhidden = 128\nquantisation = 0.0075\n";
        assert_eq!(precision(before), Precision::F64);
        // A flag still chooses.
        let flagged = Config::resolve_tables(
            text(before).parse().unwrap(),
            flags(&[(
                "network",
                toml::Table::from_iter([("precision".to_string(), "f32".into())]).into(),
            )]),
        )
        .unwrap();
        assert_eq!(flagged.search.network.precision, Precision::F32);
        // A file that sets some sizes, or names its precision, is read as it says.
        assert_eq!(
            precision("encoder = \"gru\"\n[network]\nhidden = 32\n"),
            Precision::F32
        );
        let named = format!("{before}precision = \"f32\"\n");
        assert_eq!(precision(&named), Precision::F32);
        // Every config.toml written now names its precision, so it reads back as itself.
        let c = Config::parse(&text("encoder = \"seq2seq\"")).unwrap();
        assert!(c.to_toml().contains("precision = \"f32\""));
        assert_eq!(Config::parse(&c.to_toml()).unwrap(), c);
    }

    /// `text` without its lines that start with `prefix`: a run's own config.toml as it was
    /// written before the keys so named existed.
    fn without_lines(text: &str, prefix: &str) -> String {
        text.lines()
            .filter(|l| !l.starts_with(prefix))
            .map(|l| format!("{l}\n"))
            .collect()
    }

    #[test]
    fn aurora_csc_reinserts_as_the_container_update_and_older_run_files_as_before() {
        use crate::search::Reinsertion;
        let reinsertion = |file: &str| Config::parse(file).unwrap().search.reinsertion;
        let paper = "task = \"maze\"\npreset = \"aurora-csc\"\nvariant = \"incremental\"\n";
        assert_eq!(reinsertion(paper), Reinsertion::ContainerUpdate);
        assert_eq!(reinsertion("variant = \"incremental\""), Reinsertion::Plain);
        // A run's own config.toml from before the key lists every search key but this one,
        // and re-inserted plainly.
        let written = Config::parse(paper).unwrap().to_toml();
        assert!(
            written.contains("reinsertion = \"container-update\""),
            "{written}"
        );
        let before = without_lines(&written, "reinsertion");
        assert_eq!(reinsertion(&before), Reinsertion::Plain);
        // A file that sets a few keys, or names the key, is read as it says.
        let some = format!("{paper}rebuild_period = 5\n");
        assert_eq!(reinsertion(&some), Reinsertion::ContainerUpdate);
        assert_eq!(
            Config::parse(&written).unwrap(),
            Config::parse(paper).unwrap()
        );
    }

    #[test]
    fn the_reinsertion_order_is_the_slots_unless_a_file_names_birth() {
        use crate::search::ReinsertionOrder;
        let order = |file: &str| Config::parse(file).unwrap().search.reinsertion_order;
        let paper = "task = \"maze\"\npreset = \"aurora-csc\"\nvariant = \"incremental\"\n";
        assert_eq!(order(paper), ReinsertionOrder::Slot);
        assert_eq!(order("preset = \"thesis-code\""), ReinsertionOrder::Slot);
        let birth = format!("{paper}reinsertion_order = \"birth\"\n");
        assert_eq!(order(&birth), ReinsertionOrder::Birth);
        let written = Config::parse(&birth).unwrap().to_toml();
        assert!(
            written.contains("reinsertion_order = \"birth\""),
            "{written}"
        );
        // A run's own config.toml from before the key re-inserts in slot order.
        let before = without_lines(&written, "reinsertion_order");
        assert_eq!(order(&before), ReinsertionOrder::Slot);
        let bad = format!("{paper}reinsertion_order = \"age\"\n");
        let msg = Config::parse(&bad).unwrap_err().to_string();
        assert!(
            msg.contains("reinsertion_order") && !msg.contains('\n'),
            "{msg}"
        );
    }

    #[test]
    fn unknown_keys_are_refused_at_every_level() {
        let err =
            |pairs: &[(&str, toml::Value)]| Config::resolve(None, flags(pairs)).unwrap_err().0;
        let mut ballistic = toml::Table::new();
        ballistic.insert("gene_mn".into(), 0.05.into());
        let msg = err(&[("ballistic", ballistic.into())]);
        assert!(
            msg.starts_with("unknown setting `ballistic.gene_mn`"),
            "{msg}"
        );
        assert!(msg.contains("gene_min"), "{msg}");
        let mut nested = toml::Table::new();
        nested.insert("foo".into(), toml::Table::new().into());
        let msg = err(&[("ballistic", nested.into())]);
        assert!(msg.starts_with("unknown setting `ballistic.foo`"), "{msg}");
        let msg = err(&[("seeed", 3.into())]);
        assert!(msg.starts_with("unknown setting `seeed`"), "{msg}");
        // The keys a config writes are all accepted, `encoder` too.
        let c = Config::preset(Preset::Thesis, Variant::Incremental);
        let table = toml::Table::try_from(&c).unwrap();
        assert_eq!(
            Config::resolve_tables(table, toml::Table::new()).unwrap(),
            c
        );
    }

    #[test]
    fn bad_values_are_named() {
        let err =
            |pairs: &[(&str, toml::Value)]| Config::resolve(None, flags(pairs)).unwrap_err().0;
        assert!(err(&[("generations", 0.into())]).contains("generations must be at least 1"));
        assert!(err(&[("threshold", 0.0.into())]).contains("threshold must be"));
        assert!(err(&[("epsilon", 1.0.into())]).contains("epsilon must be in [0, 1)"));
        assert!(err(&[("variant", "nope".into())]).contains("variant"));
        assert!(err(&[("rule", "nope".into())]).contains("cully2019"));
        assert!(err(&[("no_such_key", 1.into())]).contains("no_such_key"));
        // Values of the flattened search settings are named by their path too.
        let network = toml::Table::from_iter([("precision".to_string(), "f16".into())]);
        let msg = err(&[("network", network.into())]);
        assert!(
            msg.starts_with("network.precision: `f16` is not a choice here; choose `f64`"),
            "{msg}"
        );
        // serde's words become a user's: the choices, or what a number must be.
        assert_eq!(
            err(&[("variant", "nope".into())]),
            "variant: `nope` is not a choice here; choose `handcoded`, `genotype`, `incremental`, `pretrained`"
        );
        assert_eq!(
            err(&[("offspring", "many".into())]),
            "offspring: string \"many\", expected a whole number of at least 0"
        );
        assert_eq!(
            err(&[("discard_clones", 3.into())]),
            "discard_clones: integer `3`, expected true or false"
        );
        assert!(err(&[("offspring", "many".into())]).starts_with("offspring: "));
        assert!(err(&[("generations", (-5).into())])
            .contains("generations must be at least 1 (got -5)"));
        for msg in [
            err(&[("variant", "nope".into())]),
            err(&[("no_such_key", 1.into())]),
        ] {
            assert!(!msg.contains('\n'), "{msg}");
        }
    }
}

/// The validator's contract under random input: a configuration resolves, round-trips through
/// its `config.toml` and builds its search, or it is refused in one line; never a panic.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    /// Keys a configuration has (and a few it has not), as dotted paths.
    const KEYS: &[&str] = &[
        "task",
        "variant",
        "preset",
        "seed",
        "generations",
        "offspring",
        "initial_population",
        "initial_batches",
        "initialisation",
        "rule",
        "batch",
        "epsilon",
        "novelty_neighbours",
        "threshold",
        "threshold_rule",
        "vat_k",
        "csc_alpha",
        "csc_period",
        "csc_target",
        "rebuild_period",
        "reinsertion",
        "reinsertion_order",
        "curiosity",
        "mutation",
        "mutation_eta",
        "mutation_rate",
        "discard_clones",
        "encoder",
        "train_initial",
        "retrain_after",
        "pretrain_grid",
        "reference_grid",
        "reference_threshold",
        "reference_seed",
        "ballistic.gene_min",
        "ballistic.gene_max",
        "ballistic.gene_offset",
        "ballistic.gene_scale",
        "ballistic.genotype_descriptor",
        "air_hockey.time_step",
        "air_hockey.phase1_time_step",
        "air_hockey.motor_stiffness",
        "air_hockey.motor_damping",
        "network.latent",
        "network.hidden",
        "network.quantisation",
        "network.token_grid",
        "training.procedure",
        "training.epochs",
        "training.batch_size",
        "training.learning_rate",
        "training.lr_decay",
        "training.clip_norm",
        "training.adagrad_initial",
        "training.splits",
        "training.validation_fraction",
        "training.early_stop_window",
        "training.max_epochs",
        "training.check_every",
        "training.trend_window",
        "training.small_dataset",
        "no_such_key",
        "ballistic.no_such_key",
        "training.no_such_table.key",
    ];

    /// Names the enums take, and some they do not.
    const WORDS: &[&str] = &[
        "thesis",
        "cully2019",
        "handcoded",
        "genotype",
        "incremental",
        "pretrained",
        "ballistic",
        "air-hockey",
        "ae",
        "mlp",
        "lstm",
        "gru",
        "seq2seq",
        "lstm-thesis-code",
        "as-is",
        "archive-rule",
        "snapshot",
        "sequential",
        "fixed",
        "vat",
        "csc",
        "bounded",
        "clip",
        "raw",
        "phenotype",
        "",
        "nope",
    ];

    fn value() -> impl Strategy<Value = toml::Value> {
        prop_oneof![
            (-3i64..300).prop_map(toml::Value::Integer),
            any::<i64>().prop_map(toml::Value::Integer),
            prop::num::f64::ANY.prop_map(toml::Value::Float),
            (-2.0f64..2.0).prop_map(toml::Value::Float),
            prop::sample::select(WORDS).prop_map(|w| toml::Value::String(w.into())),
            any::<bool>().prop_map(toml::Value::Boolean),
            prop::collection::vec(-5i64..400, 0..4).prop_map(|v| toml::Value::Array(
                v.into_iter().map(toml::Value::Integer).collect()
            )),
            Just(toml::Value::Table(toml::Table::new())),
        ]
    }

    fn table() -> impl Strategy<Value = toml::Table> {
        prop::collection::vec((prop::sample::select(KEYS), value()), 0..8).prop_map(|pairs| {
            let mut t = toml::Table::new();
            for (key, v) in pairs {
                let path: Vec<&str> = key.split('.').collect();
                let mut at = &mut t;
                for part in &path[..path.len() - 1] {
                    let entry = at
                        .entry(part.to_string())
                        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                    if !entry.is_table() {
                        *entry = toml::Value::Table(toml::Table::new());
                    }
                    at = entry.as_table_mut().expect("a table");
                }
                at.insert(path[path.len() - 1].to_string(), v);
            }
            t
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn a_config_resolves_and_starts_or_is_refused_in_one_line(file in table(), flags in table()) {
            match Config::resolve_tables(file, flags) {
                Ok(config) => {
                    let again = Config::parse(&config.to_toml());
                    prop_assert_eq!(again.as_ref().ok(), Some(&config));
                    let pool = crate::search::worker_pool(1).unwrap();
                    if let Err(e) = crate::search::Search::new(config.search.clone(), config.task(), pool) {
                        let msg = e.to_string();
                        prop_assert!(!msg.is_empty() && !msg.contains('\n'), "{}", msg);
                    }
                }
                Err(UsageError(msg)) => {
                    prop_assert!(!msg.is_empty() && !msg.contains('\n'), "{}", msg);
                }
            }
        }
    }
}
