//! The house rules of ARCHITECTURE.md, checked on the source: every `crate::` import points
//! down the layers (or within a layer), no function in src/ is over 80 lines, the library has no
//! `Result<_, String>`, and router names are spelt out only in `route/kind.rs`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The layers, bottom first: a module may import its own layer and those below it.
const LAYERS: &[&[&str]] = &[
    &["chip", "files"],
    &["profile"],
    &["sim"],
    &["health"],
    &["interlock"],
    &["board"],
    &["vision"],
    &["rl"],
    &["route"],
    &["engine"],
    &["store"],
    &["study"],
    &["assay"],
    &["tui"],
    &["cmd", "fuzzing"],
    &["main"],
];

/// Longest function allowed in src/, in lines.
const MAX_FN_LINES: usize = 80;

fn rank(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .expect("read src")
        .flatten()
        .map(|e| e.path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a file of src/ belongs to (`lib` for lib.rs).
fn module_of(file: &Path) -> String {
    let rel = file.strip_prefix(src()).expect("under src");
    let first = rel.components().next().expect("component");
    first.as_os_str().to_string_lossy().trim_end_matches(".rs").to_string()
}

/// The source without comments, strings and character literals (blanked to spaces, newlines
/// kept), so braces and paths are counted only in code.
fn code_only(text: &str) -> String {
    let b: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == '/' && b.get(i + 1) == Some(&'/') {
            while i < b.len() && b[i] != '\n' {
                out.push(' ');
                i += 1;
            }
        } else if c == '"' || (c == 'r' && b.get(i + 1) == Some(&'"')) {
            let raw = c == 'r';
            out.push(' ');
            i += if raw { 2 } else { 1 };
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' && !raw {
                    out.push(' ');
                    i += 1;
                }
                out.push(if b.get(i) == Some(&'\n') { '\n' } else { ' ' });
                i += 1;
            }
            out.push(' ');
            i += 1;
        } else if c == '\'' && b.get(i + 1) == Some(&'\\') {
            // An escaped character literal: '\n', '\'', '\\', '\u{7f}'.
            let mut j = i + 3;
            while j < b.len() && b[j] != '\'' {
                j += 1;
            }
            for _ in i..=j.min(b.len() - 1) {
                out.push(' ');
            }
            i = j + 1;
        } else if c == '\'' && b.get(i + 2) == Some(&'\'') {
            out.push_str("   ");
            i += 3;
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

/// The top-level modules named after `crate::` in `code`, including those in `use crate::{..}`.
fn crate_imports(code: &str) -> Vec<String> {
    let mut out = Vec::new();
    let ident = |s: &str| -> String { s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect() };
    for (at, _) in code.match_indices("crate::") {
        let rest = &code[at + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let mut depth = 0;
            let mut start = true;
            for (k, ch) in group.char_indices() {
                match ch {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => start = true,
                    c if start && (c.is_alphanumeric() || c == '_') => {
                        out.push(ident(&group[k..]));
                        start = false;
                    }
                    _ => {}
                }
            }
        } else {
            out.push(ident(rest));
        }
    }
    out.retain(|m| !m.is_empty());
    out
}

#[test]
fn every_import_points_down_the_layers() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut graph: BTreeMap<String, std::collections::BTreeSet<String>> = BTreeMap::new();
    let mut climbs = Vec::new();
    for f in &files {
        let module = module_of(f);
        if module == "lib" {
            continue;
        }
        let from = rank(&module).unwrap_or_else(|| panic!("{}: module '{module}' is in no layer", f.display()));
        let code = code_only(&std::fs::read_to_string(f).expect("read"));
        for target in crate_imports(&code) {
            let to = rank(&target).unwrap_or_else(|| panic!("{}: imports unknown module '{target}'", f.display()));
            if target != module {
                graph.entry(module.clone()).or_default().insert(target.clone());
            }
            if to > from {
                climbs.push(format!("{} ({module}) imports {target}", f.display()));
            }
        }
    }
    assert!(climbs.is_empty(), "imports that climb a layer:\n{}", climbs.join("\n"));
    assert!(graph.len() >= 10, "the check found too few modules: {graph:?}");
    assert!(
        graph["engine"].contains("interlock") && graph["route"].contains("rl"),
        "{graph:?}"
    );
}

#[test]
fn the_layer_check_catches_a_climbing_import() {
    let code = code_only("use crate::{chip::Coord, engine::Engine};\n// use crate::tui;\nlet s = \"crate::cmd\";");
    assert_eq!(crate_imports(&code), vec!["chip", "engine"]);
    assert!(rank("engine") > rank("chip"));
}

/// (file, first line, length) of every function body in `code`.
fn function_lengths(code: &str) -> Vec<(usize, usize)> {
    let lines: Vec<&str> = code.lines().collect();
    let mut out = Vec::new();
    for (k, line) in lines.iter().enumerate() {
        let t = line.trim_start();
        let is_fn = t.starts_with("fn ")
            || ["pub ", "pub(crate) ", "pub(super) ", "async ", "const ", "unsafe "]
                .iter()
                .any(|p| t.starts_with(p) && t.contains("fn ") && t.find("fn ") < t.find('('));
        if !is_fn {
            continue;
        }
        let mut depth = 0i32;
        let mut opened = false;
        for (j, l) in lines.iter().enumerate().skip(k) {
            for ch in l.chars() {
                match ch {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    ';' if !opened && depth == 0 => break,
                    _ => {}
                }
            }
            if !opened && l.trim_end().ends_with(';') {
                break;
            }
            if opened && depth <= 0 {
                out.push((k + 1, j - k + 1));
                break;
            }
        }
    }
    out
}

#[test]
fn no_function_in_src_is_over_80_lines() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut long = Vec::new();
    let mut counted = 0;
    for f in &files {
        let code = code_only(&std::fs::read_to_string(f).expect("read"));
        for (line, len) in function_lengths(&code) {
            counted += 1;
            if len > MAX_FN_LINES {
                long.push(format!("{}:{line}: {len} lines", f.display()));
            }
        }
    }
    assert!(counted > 300, "only {counted} functions found");
    assert!(
        long.is_empty(),
        "functions over {MAX_FN_LINES} lines:\n{}",
        long.join("\n")
    );
}

#[test]
fn the_length_check_measures_a_function() {
    let code = "fn a() {\n    let x = 1;\n}\n\npub fn b(\n    y: u8,\n) -> u8 {\n    y\n}\nfn c();\n";
    assert_eq!(function_lengths(code), vec![(1, 3), (5, 5)]);
}

#[test]
fn the_library_returns_typed_errors() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let bad: Vec<String> = files
        .iter()
        .filter(|f| !f.ends_with("main.rs"))
        .filter(|f| {
            let code = code_only(&std::fs::read_to_string(f).expect("read")).replace(char::is_whitespace, "");
            result_of_string(&code)
        })
        .map(|f| f.display().to_string())
        .collect();
    assert!(bad.is_empty(), "Result<_, String> in: {bad:?}");
}

/// Whether whitespace-free `code` has a `Result<…, String>`.
fn result_of_string(code: &str) -> bool {
    code.match_indices("Result<").any(|(at, _)| {
        let mut depth = 0;
        let mut last_arg = String::new();
        for ch in code[at + "Result<".len()..].chars() {
            match ch {
                '<' | '(' | '[' => depth += 1,
                '>' if depth == 0 => return last_arg == "String",
                '>' | ')' | ']' => depth -= 1,
                ',' if depth == 0 => last_arg.clear(),
                c => last_arg.push(c),
            }
        }
        false
    })
}

#[test]
fn router_names_are_spelt_only_in_router_kind() {
    let names = [
        "static",
        "adaptive",
        "oracle",
        "rl",
        "rl-raw",
        "rl-online",
        "rl-health",
        "rl-twin",
    ];
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut found = Vec::new();
    for f in files.iter().filter(|f| !f.ends_with("route/kind.rs")) {
        let text = std::fs::read_to_string(f).expect("read");
        for n in names {
            if text.contains(&format!("\"{n}\"")) {
                found.push(format!("{}: \"{n}\"", f.display()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "router names outside RouterKind:\n{}",
        found.join("\n")
    );
    assert!(result_of_string("fnf()->Result<Vec<u8>,String>{"));
    assert!(!result_of_string("fnf()->Result<(),Error>{"));
}
