//! The README and the pages of `docs/` still work: every relative link (and its `#anchor`)
//! points at a file and heading that exist, every `aurora` command in a shell block parses
//! with the binary's own argument parser, every file a command names exists, and every Rust
//! block is an example that `cargo test` compiles.

use std::path::{Path, PathBuf};

use clap::Parser;

// The binary's argument parser, compiled into this test as it is into `aurora`.
#[allow(dead_code)]
#[path = "../src/main.rs"]
mod binary;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// README.md and every page under docs/ (the results' own folders included).
fn pages() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "md") {
                out.push(path);
            }
        }
    }
    let mut out = vec![Path::new(ROOT).join("README.md")];
    walk(&Path::new(ROOT).join("docs"), &mut out);
    out.sort();
    out
}

/// The page's text outside fenced code blocks, and its fenced blocks as (info, body).
fn split(text: &str) -> (String, Vec<(String, String)>) {
    let (mut prose, mut blocks) = (String::new(), Vec::new());
    let mut open: Option<(String, String)> = None;
    for line in text.lines() {
        let fence = line.trim_start().strip_prefix("```");
        match (&mut open, fence) {
            (None, Some(info)) => open = Some((info.trim().to_string(), String::new())),
            (Some(_), Some(_)) => blocks.push(open.take().unwrap()),
            (Some((_, body)), None) => {
                body.push_str(line);
                body.push('\n');
            }
            (None, None) => {
                prose.push_str(line);
                prose.push('\n');
            }
        }
    }
    assert!(open.is_none(), "an unclosed code block");
    (prose, blocks)
}

/// GitHub's anchor of a heading: lower case, spaces to hyphens, punctuation dropped.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn anchors(page: &Path) -> Vec<String> {
    let (prose, _) = split(&std::fs::read_to_string(page).unwrap());
    prose
        .lines()
        .filter_map(|l| l.strip_prefix('#'))
        .map(|l| slug(l.trim_start_matches('#')))
        .collect()
}

/// The targets of the page's `[text](target)` and `![alt](target)` links, outside code.
fn links(prose: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = prose;
    while let Some(i) = rest.find("](") {
        let after = &rest[i + 2..];
        let Some(end) = after.find(')') else { break };
        out.push(after[..end].to_string());
        rest = &after[end..];
    }
    out
}

#[test]
fn slugs_follow_github() {
    assert_eq!(slug(" As a library (ask/tell)"), "as-a-library-asktell");
    assert_eq!(
        slug("Quality: fitness, selectors and QD metrics"),
        "quality-fitness-selectors-and-qd-metrics"
    );
    assert_eq!(
        slug("The hard maze against the AURORA-CSC paper (issue 26, partly)"),
        "the-hard-maze-against-the-aurora-csc-paper-issue-26-partly"
    );
}

#[test]
fn every_relative_link_points_at_a_file_and_heading_that_exist() {
    let mut broken = Vec::new();
    let mut checked = 0;
    for page in pages() {
        let (prose, _) = split(&std::fs::read_to_string(&page).unwrap());
        for target in links(&prose) {
            if target.starts_with("http://") || target.starts_with("https://") {
                continue;
            }
            checked += 1;
            let (file, anchor) = match target.split_once('#') {
                Some((f, a)) => (f, Some(a)),
                None => (target.as_str(), None),
            };
            let path = if file.is_empty() {
                page.clone()
            } else {
                page.parent().unwrap().join(file)
            };
            if !path.exists() {
                broken.push(format!("{}: {target} (no such file)", page.display()));
            } else if let Some(a) = anchor {
                if !anchors(&path).iter().any(|h| h == a) {
                    broken.push(format!("{}: {target} (no such heading)", page.display()));
                }
            }
        }
    }
    assert!(checked > 30, "only {checked} links found");
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

/// A shell line's words, its comment dropped; `None` for a line that is no command.
fn words(line: &str) -> Option<Vec<String>> {
    let line = match line.find(" #") {
        Some(i) => &line[..i],
        None => line,
    };
    let mut out = Vec::new();
    let (mut word, mut quote) = (String::new(), None);
    for c in line.trim().chars() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, ' ') => {
                if !word.is_empty() {
                    out.push(std::mem::take(&mut word));
                }
            }
            _ => word.push(c),
        }
    }
    if !word.is_empty() {
        out.push(word);
    }
    (!out.is_empty()).then_some(out)
}

#[test]
fn every_command_parses_and_names_files_that_exist() {
    let mut failures = Vec::new();
    let (mut parsed, mut files) = (0, 0);
    for page in pages() {
        let (_, blocks) = split(&std::fs::read_to_string(&page).unwrap());
        for (info, body) in blocks {
            if !matches!(info.as_str(), "sh" | "bash" | "console") {
                continue;
            }
            // A line continued with a backslash is one command.
            for line in body.replace("\\\n", " ").lines() {
                let Some(w) = words(line) else { continue };
                // A line may chain commands (`a && b`): check each.
                for command in w.split(|x| x == "&&" || x == ";") {
                    let args: Vec<&str> = match command {
                        [cargo, run, release, dashdash, rest @ ..]
                            if cargo == "cargo"
                                && run == "run"
                                && release == "--release"
                                && dashdash == "--" =>
                        {
                            std::iter::once("aurora")
                                .chain(rest.iter().map(String::as_str))
                                .collect()
                        }
                        [first, ..] if first == "aurora" => {
                            command.iter().map(String::as_str).collect()
                        }
                        [cargo, run, release, example, name, ..]
                            if cargo == "cargo"
                                && run == "run"
                                && release == "--release"
                                && example == "--example" =>
                        {
                            files += 1;
                            let path = Path::new(ROOT).join("examples").join(format!("{name}.rs"));
                            if !path.is_file() {
                                failures.push(format!(
                                    "{}: {line}: no {}",
                                    page.display(),
                                    path.display()
                                ));
                            }
                            continue;
                        }
                        [python, script, ..]
                            if python.starts_with("python") && script.ends_with(".py") =>
                        {
                            files += 1;
                            if !Path::new(ROOT).join(script).is_file() {
                                failures.push(format!("{}: {line}: no {script}", page.display()));
                            }
                            continue;
                        }
                        _ => continue,
                    };
                    parsed += 1;
                    if let Err(e) = binary::Cli::try_parse_from(&args) {
                        let first = e.to_string().lines().next().unwrap_or_default().to_string();
                        failures.push(format!("{}: {line}: {first}", page.display()));
                    }
                    // A --config file in the repository must exist.
                    for pair in args.windows(2) {
                        if pair[0] == "--config" && pair[1].starts_with("docs/") {
                            files += 1;
                            if !Path::new(ROOT).join(pair[1]).is_file() {
                                failures.push(format!(
                                    "{}: {line}: no {}",
                                    page.display(),
                                    pair[1]
                                ));
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(
        parsed >= 15 && files >= 1,
        "only {parsed} commands and {files} files found"
    );
    // The parser refuses what the binary refuses.
    assert!(binary::Cli::try_parse_from(["aurora", "run", "--variant", "bogus"]).is_err());
    assert!(binary::Cli::try_parse_from(["aurora", "run", "--variant", "genotype"]).is_ok());
    assert!(
        failures.is_empty(),
        "commands that no longer work:\n{}",
        failures.join("\n")
    );
}

#[test]
fn every_rust_block_is_a_compiled_example() {
    let examples: Vec<String> = std::fs::read_dir(Path::new(ROOT).join("examples"))
        .unwrap()
        .map(|e| std::fs::read_to_string(e.unwrap().path()).unwrap())
        .collect();
    let mut found = 0;
    for page in pages() {
        let (_, blocks) = split(&std::fs::read_to_string(&page).unwrap());
        for (info, body) in blocks {
            if info == "rust" {
                found += 1;
                assert!(
                    examples.contains(&body),
                    "{}: a Rust block that is not a file of examples/ verbatim",
                    page.display()
                );
            }
        }
    }
    assert!(found >= 1);
    // The crate's first page shows examples/ask_tell.rs itself.
    let lib = std::fs::read_to_string(Path::new(ROOT).join("src/lib.rs")).unwrap();
    assert!(lib.contains("#![doc = include_str!(\"../examples/ask_tell.rs\")]"));
}
