//! The library's layers, checked: each top-level module uses only modules of lower layers
//! (test code aside), so nothing runs back up. Reading order for a newcomer, bottom up:
//!
//! 0. `error`: how every module says what went wrong; it uses nothing of the crate.
//! 1. `geometry`, `series`, `fsutil`, `progress`, `logfile`, `parallel`, `decimal`: the cross,
//!    plotting series, files, progress, the log file, two threads, numbers as text.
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
//! Inside `solve/` the files import each other one way only: a file uses its children and files
//! beside it that use nothing of it, never the module above it (`super::X` of a `mod.rs` item,
//! `use super::*`), so the reading order of each folder runs one way.
//!
//! And one error style: below the edges (`cli`, `terminal`, `gui`), typed errors only
//! (src/error.rs).

use std::path::Path;

const LAYERS: &[&[&str]] = &[
    &["error"],
    &[
        "geometry", "series", "fsutil", "progress", "logfile", "parallel", "decimal",
    ],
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
            let found = if pattern.starts_with(',') {
                closes_a_result(&code, pattern)
            } else {
                code.contains(pattern)
            };
            if found {
                wrong.push(format!("{} {what}", relative.display()));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

/// Whether `pattern` (the last argument of a generic type and its `>`) closes a `Result<...>`
/// somewhere in `code`, not another type's (a `BTreeMap<String, String>`).
fn closes_a_result(code: &str, pattern: &str) -> bool {
    code.match_indices(pattern).any(|(at, _)| {
        // Back to the `<` that opens this argument list.
        let mut depth = 0;
        let open = code[..at].char_indices().rev().find(|&(_, c)| {
            match c {
                '>' => depth += 1,
                '<' if depth == 0 => return true,
                '<' => depth -= 1,
                _ => {}
            }
            false
        });
        open.is_some_and(|(i, _)| code[..i].trim_end().ends_with("Result"))
    })
}

#[test]
fn the_typed_error_check_tells_a_result_from_a_map() {
    assert!(closes_a_result(
        "fn f() -> Result<u8, String> {",
        ", String>"
    ));
    assert!(closes_a_result(
        "-> io::Result<Vec<Option<u8>>, String>",
        ", String>"
    ));
    assert!(!closes_a_result("m: BTreeMap<String, String>", ", String>"));
    assert!(!closes_a_result(
        "Result<BTreeMap<u8, String>, Error>",
        ", String>"
    ));
}

/// Folders whose files must not import each other in a loop.
const LOOP_FREE: &[&str] = &["solve"];

/// The module path of a file under `src/` (`solve/ground/mod.rs` is `solve::ground`).
fn module_of(relative: &Path) -> Vec<String> {
    let mut parts: Vec<String> = relative
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" {
        parts.push(stem.to_string());
    }
    parts
}

/// The modules a path written in `module` names, as deep as files go: `super::attitude::Fit`
/// from `solve::ground::mixing` is `solve::ground::attitude`, `super::Settings` is
/// `solve::ground` itself (an item of its `mod.rs`).
fn resolve(module: &[String], path: &str, is_module: &dyn Fn(&[String]) -> bool) -> Vec<String> {
    let mut at: Vec<String>;
    let mut rest = path;
    if let Some(r) = rest.strip_prefix("crate::") {
        at = Vec::new();
        rest = r;
    } else {
        at = module.to_vec();
        while let Some(r) = rest.strip_prefix("super::") {
            at.pop();
            rest = r;
        }
    }
    for name in rest.split("::") {
        let name: String = name
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if name.is_empty() {
            break;
        }
        let mut next = at.clone();
        next.push(name);
        if !is_module(&next) {
            break;
        }
        at = next;
    }
    at
}

/// The paths a file's code writes that start with `crate::` or `super::`, groups expanded
/// (`use super::{a, b::C}` gives `super::a` and `super::b::C`).
fn paths_in(code: &str) -> Vec<String> {
    let mut out = Vec::new();
    for start in ["crate::", "super::"] {
        for (at, _) in code.match_indices(start) {
            if at > 0 {
                let before = code[..at].chars().next_back().unwrap();
                if before.is_ascii_alphanumeric() || before == '_' || before == ':' {
                    continue;
                }
            }
            let tail = &code[at..];
            let end = tail
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == ':'))
                .unwrap_or(tail.len());
            let head = &tail[..end];
            if head.ends_with("::") && tail[end..].starts_with('{') {
                let close = tail[end..].find('}').map_or(tail.len(), |c| end + c);
                for item in tail[end + 1..close].split(',') {
                    out.push(format!("{head}{}", item.trim()));
                }
            } else {
                out.push(head.to_string());
            }
        }
    }
    out
}

#[test]
fn files_inside_solve_import_each_other_one_way() {
    let sources = sources();
    let modules: std::collections::BTreeSet<Vec<String>> =
        sources.iter().map(|s| module_of(&s.relative)).collect();
    let is_module = |m: &[String]| modules.contains(m);
    for folder in LOOP_FREE {
        let inside = |m: &[String]| m.first().is_some_and(|f| f == folder);
        let mut edges: std::collections::BTreeMap<
            Vec<String>,
            std::collections::BTreeSet<Vec<String>>,
        > = Default::default();
        for s in sources.iter().filter(|s| s.top == *folder) {
            let own = module_of(&s.relative);
            edges.entry(own.clone()).or_default();
            // A module uses the modules it declares.
            if own.len() > 1 {
                let parent = own[..own.len() - 1].to_vec();
                edges.entry(parent).or_default().insert(own.clone());
            }
            let code: String = s
                .code
                .lines()
                .filter(|l| !l.trim_start().starts_with("//"))
                .collect::<Vec<_>>()
                .join("\n");
            for path in paths_in(&code) {
                let target = resolve(&own, &path, &is_module);
                if target != own && inside(&target) {
                    edges.entry(own.clone()).or_default().insert(target);
                }
            }
        }
        // Depth-first search for a cycle.
        fn visit(
            m: &Vec<String>,
            edges: &std::collections::BTreeMap<
                Vec<String>,
                std::collections::BTreeSet<Vec<String>>,
            >,
            state: &mut std::collections::BTreeMap<Vec<String>, u8>,
            stack: &mut Vec<Vec<String>>,
        ) -> Option<Vec<Vec<String>>> {
            match state.get(m) {
                Some(2) => return None,
                Some(1) => {
                    let from = stack.iter().position(|s| s == m).unwrap();
                    let mut cycle = stack[from..].to_vec();
                    cycle.push(m.clone());
                    return Some(cycle);
                }
                _ => {}
            }
            state.insert(m.clone(), 1);
            stack.push(m.clone());
            for next in edges.get(m).into_iter().flatten() {
                if let Some(c) = visit(next, edges, state, stack) {
                    return Some(c);
                }
            }
            stack.pop();
            state.insert(m.clone(), 2);
            None
        }
        let mut state = Default::default();
        for m in edges.keys() {
            let mut stack = Vec::new();
            if let Some(cycle) = visit(m, &edges, &mut state, &mut stack) {
                let names: Vec<String> = cycle.iter().map(|m| m.join("::")).collect();
                panic!(
                    "files inside {folder}/ import each other in a loop: {}",
                    names.join(" -> ")
                );
            }
        }
    }
}

#[test]
fn the_loop_check_sees_a_loop() {
    // A child that names an item of its parent's mod.rs is a loop with the parent's use of it.
    let module = |s: &str| s.split("::").map(String::from).collect::<Vec<_>>();
    let known = [
        module("solve"),
        module("solve::ground"),
        module("solve::ground::mixing"),
    ];
    let is_module = |m: &[String]| known.iter().any(|k| k == m);
    let own = module("solve::ground::mixing");
    assert_eq!(
        resolve(&own, "super::Settings", &is_module),
        module("solve::ground")
    );
    assert_eq!(
        resolve(&own, "super::super::error::FitError", &is_module),
        module("solve")
    );
    assert_eq!(
        resolve(&own, "crate::solve::ground::mixing::Mixing", &is_module),
        own
    );
    assert_eq!(
        paths_in("use super::{attitude, mixing::Mixing};"),
        ["super::attitude", "super::mixing::Mixing"]
    );
    assert_eq!(paths_in("use super::*;"), ["super::"]);
}
