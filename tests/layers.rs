//! The library's layers, checked: each top-level module uses only modules of lower layers
//! (test code aside), so nothing runs back up. Reading order for a newcomer, bottom up:
//!
//! 0. `error`: how every module says what went wrong; it uses nothing of the crate.
//! 1. `geometry`, `series`, `fsutil`, `progress`, `logfile`: the cross, plotting series, files,
//!    progress, the log file.
//! 2. `log`: logs in and out.
//! 3. `coefficients`: the coefficient file, the correction formula and its derivative filter.
//! 4. `sim`, `solve`, `coverage`: simulation, the two stages, the rotation's coverage; none of
//!    them uses another.
//! 5. `link`: the instrument link, its session and recording (which use coverage and the
//!    solve's check of a recording).
//! 6. `report`: the calibration report.
//! 7. `terminal`, `gui`: the terminal views and the desktop app.
//! 8. `cli`: the command line, which starts any of them.
//!
//! And one error style: below the edges (`cli`, `terminal`, `gui`), typed errors only
//! (src/error.rs).

use std::path::Path;

const LAYERS: &[&[&str]] = &[
    &["error"],
    &["geometry", "series", "fsutil", "progress", "logfile"],
    &["log"],
    &["coefficients"],
    &["sim", "solve", "coverage"],
    &["link"],
    &["report"],
    &["terminal", "gui"],
    &["cli"],
];

fn layer(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// The source without its `#[cfg(test)]` items (the test code may use anything).
fn without_tests(source: &str) -> String {
    let mut out = String::new();
    let mut rest = source;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let item = &rest[at..];
        // Skip to the end of the item: its braces balanced, or its `;`.
        let mut depth = 0usize;
        let mut end = item.len();
        for (i, ch) in item.char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = i + 1;
                        break;
                    }
                }
                ';' if depth == 0 => {
                    end = i + 1;
                    break;
                }
                _ => {}
            }
        }
        rest = &item[end..];
    }
    out.push_str(rest);
    out
}

/// A module's unit tests in their own file (`x/tests.rs`, `mod tests;` under `#[cfg(test)]`).
fn is_unit_tests(relative: &Path) -> bool {
    relative.file_name().is_some_and(|n| n == "tests.rs")
}

fn rust_files(path: &Path, out: &mut Vec<std::path::PathBuf>) {
    if path.is_dir() {
        for entry in std::fs::read_dir(path).unwrap() {
            rust_files(&entry.unwrap().path(), out);
        }
    } else if path.extension().is_some_and(|e| e == "rs") {
        out.push(path.to_path_buf());
    }
}

/// A source file of the crate (not a unit-test file): its path under `src/`, its top-level
/// module, and its code without `#[cfg(test)]` items.
struct Source {
    relative: std::path::PathBuf,
    top: String,
    code: String,
}

fn sources() -> Vec<Source> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files
        .iter()
        .filter_map(|file| {
            let relative = file.strip_prefix(&src).unwrap().to_path_buf();
            if is_unit_tests(&relative) {
                return None;
            }
            let top = relative.components().next().unwrap().as_os_str();
            let top = top.to_string_lossy().trim_end_matches(".rs").to_string();
            let code = without_tests(&std::fs::read_to_string(file).unwrap());
            Some(Source {
                relative,
                top,
                code,
            })
        })
        .collect()
}

#[test]
fn no_module_uses_a_layer_above_its_own_or_beside_it() {
    let mut wrong = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for Source {
        relative,
        top,
        code,
    } in sources()
    {
        if top == "lib" || top == "main" {
            continue;
        }
        let own = layer(&top).unwrap_or_else(|| panic!("{top} is in no layer: add it"));
        seen.insert(top.clone());
        for (at, _) in code.match_indices("crate::") {
            let used: String = code[at + 7..]
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || *c == '_')
                .collect();
            if used.is_empty() || used == top {
                continue;
            }
            match layer(&used) {
                Some(l) if l < own => {}
                _ => wrong.push(format!(
                    "{} (layer {own}) uses crate::{used}",
                    relative.display()
                )),
            }
        }
    }
    wrong.sort();
    wrong.dedup();
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    // Every layer's module exists (a renamed module is renamed here too).
    for m in LAYERS.iter().flat_map(|l| l.iter()) {
        assert!(seen.contains(*m), "no module {m}");
    }
}

/// The edges: they may use `anyhow` and carry messages as strings (src/error.rs).
const EDGES: &[&str] = &["cli", "terminal", "gui", "main"];

#[test]
fn library_modules_say_what_went_wrong_with_typed_errors() {
    let mut wrong = Vec::new();
    for Source {
        relative,
        top,
        code,
    } in sources()
    {
        if EDGES.contains(&top.as_str()) {
            continue;
        }
        let code: String = code
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        // One statement per piece, whitespace folded, so a signature split over lines is seen.
        let code: String = code.split_whitespace().collect::<Vec<_>>().join(" ");
        for (what, pattern) in [
            ("uses anyhow", "anyhow"),
            ("returns Result<_, String>", ", String>"),
            ("returns Result<_, &str>", ", &'static str>"),
        ] {
            if code.contains(pattern) {
                wrong.push(format!("{} {what}", relative.display()));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
