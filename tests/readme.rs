//! The README and the guide as a newcomer meets them: the README stays
//! short, every command in its `sh` blocks runs as written (the fast ones;
//! the rest are named and skipped for a stated reason), and every relative
//! link and image in the README and `docs/` resolves, anchors included.
//! (Web links are not followed: CI has no general network.)

mod common;

use common::sh_blocks;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The lines of every ```sh block of a Markdown text.
fn sh_lines(markdown: &str) -> Vec<String> {
    sh_blocks(markdown)
        .iter()
        .flat_map(|b| b.lines())
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty())
        .collect()
}

/// Why a README command is not run here, if it is not.
fn skip_reason(args: &[&str]) -> Option<&'static str> {
    match args.first().copied() {
        Some("view") => Some("opens the Rerun viewer (a GUI)"),
        _ => None,
    }
}

#[test]
fn readme_is_at_most_12_kb() {
    let n = std::fs::metadata(repo().join("README.md")).unwrap().len();
    assert!(n <= 12 * 1024, "README.md is {n} bytes; the limit is 12 KB");
}

#[test]
fn every_readme_command_runs_as_written() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    // The commands run in a scratch directory that sees the repository's
    // scenes, models and experiments, so their outputs (out/…) do not land
    // in the source tree.
    let work = tempfile::tempdir().unwrap();
    for dir in ["scenes", "models", "experiments"] {
        std::os::unix::fs::symlink(repo().join(dir), work.path().join(dir)).unwrap();
    }
    let mut ran = Vec::new();
    for line in sh_lines(&readme) {
        let command = line.split(" # ").next().unwrap().trim();
        if command.starts_with("pip install") && command.contains("cargo test") {
            continue; // the test command: this suite itself
        }
        let Some(rest) = command.strip_prefix("cargo run --release -- ") else {
            panic!("README command not understood by this test: {command}");
        };
        let args: Vec<&str> = rest.split_whitespace().collect();
        if ran.iter().any(|r| r == command) {
            continue; // the first screen's command again, in the tour
        }
        if let Some(why) = skip_reason(&args) {
            eprintln!("not run: {command} ({why})");
            continue;
        }
        let o = Command::new(env!("CARGO_BIN_EXE_piezostep"))
            .args(&args)
            .arg("--quiet")
            .current_dir(work.path())
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "README command failed: {command}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        ran.push(command.to_string());
    }
    for sub in ["rom", "run", "sweep", "compare"] {
        let prefix = format!("cargo run --release -- {sub} ");
        assert!(
            ran.iter().any(|c| c.starts_with(&prefix)),
            "the README's tour has no `{sub}` command any more (ran {ran:?})"
        );
    }
    // What the first screen promises of the main job.
    let rrd = work.path().join("out/tripod/tripod.rrd");
    assert!(
        rrd.is_file(),
        "the README's first command writes {}",
        rrd.display()
    );
    // The recording the tour's step 3 opens is the one step 2 wrote.
    assert!(readme.contains("view out/tripod/tripod.rrd"));
}

/// GitHub's anchor for a heading: lower case, punctuation dropped, spaces
/// to hyphens.
fn anchor(heading: &str) -> String {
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

fn anchors(markdown: &str) -> Vec<String> {
    let mut in_code = false;
    let mut out = Vec::new();
    for line in markdown.lines() {
        if line.starts_with("```") {
            in_code = !in_code;
        }
        if !in_code && line.starts_with('#') {
            out.push(anchor(line.trim_start_matches('#')));
        }
    }
    out
}

/// `(target)` of every `[text](target)` outside code blocks and spans.
fn links(markdown: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, block) in markdown.split("```").enumerate() {
        if i % 2 == 1 {
            continue;
        }
        let prose: String = block
            .split('`')
            .enumerate()
            .filter(|(k, _)| k % 2 == 0)
            .map(|(_, t)| t)
            .collect();
        let mut rest = prose.as_str();
        while let Some(at) = rest.find("](") {
            rest = &rest[at + 2..];
            if let Some(end) = rest.find(')') {
                out.push(rest[..end].to_string());
                rest = &rest[end..];
            }
        }
    }
    out
}

fn markdown_files() -> Vec<PathBuf> {
    let mut files = vec![
        repo().join("README.md"),
        repo().join("experiments/README.md"),
    ];
    for dir in ["docs", "docs/lab"] {
        for e in std::fs::read_dir(repo().join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "md") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

#[test]
fn every_link_in_the_readme_and_the_guide_resolves() {
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in markdown_files() {
        let text = std::fs::read_to_string(&file).unwrap();
        for target in links(&text) {
            if target.starts_with("http://") || target.starts_with("https://") {
                continue;
            }
            checked += 1;
            let (path, fragment) = match target.split_once('#') {
                Some((p, f)) => (p, Some(f)),
                None => (target.as_str(), None),
            };
            let dest = if path.is_empty() {
                file.clone()
            } else {
                file.parent().unwrap().join(path)
            };
            if !dest.exists() {
                broken.push(format!("{}: {target} (no such file)", file.display()));
                continue;
            }
            if let Some(f) = fragment {
                let text = std::fs::read_to_string(&dest).unwrap_or_default();
                if !anchors(&text).iter().any(|a| a == f) {
                    broken.push(format!("{}: {target} (no heading #{f})", file.display()));
                }
            }
        }
    }
    assert!(
        checked > 40,
        "only {checked} links found: is the parser broken?"
    );
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_link_checker_catches_a_broken_link_and_a_missing_anchor() {
    // The checker's parts on a known text, so the test above cannot pass
    // by finding nothing.
    let text = "# Contact angle\n[a](missing.md) `[b](in_code.md)` [c](#contact-angle)\n```\n[d](x)\n```\n";
    assert_eq!(links(text), vec!["missing.md", "#contact-angle"]);
    assert_eq!(anchors(text), vec!["contact-angle"]);
    assert_eq!(
        anchor(" Candidate explanations of the stage's ≈ 62 % (`piezostep explain`)"),
        "candidate-explanations-of-the-stages--62--piezostep-explain"
    );
}
