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
    &["experiment"],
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
        "space-time",
        "marl",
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

/// The module path of a file of src/: `rl/ppo.rs` is `[rl, ppo]`, `rl/mod.rs` is `[rl]`.
fn module_path(file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src()).expect("under src");
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if parts.last().is_some_and(|p| p == "mod" || p == "lib" || p == "main") {
        parts.pop();
    }
    parts
}

/// The file of the longest prefix of `path` that is a module file.
fn file_of(path: &[String]) -> Option<PathBuf> {
    (1..=path.len()).rev().find_map(|n| {
        let dir = path[..n].iter().fold(src(), |d, p| d.join(p));
        let file = dir.with_extension("rs");
        let modrs = dir.join("mod.rs");
        [file, modrs].into_iter().find(|f| f.is_file())
    })
}

/// Every path `code` names from `crate::`, `super::` or `self::`, as module paths seen from the
/// module `here`, with `use` groups (`a::{b::C, d}`) expanded.
fn named_paths(code: &str, here: &[String]) -> Vec<Vec<String>> {
    let chars: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    for start in ["crate::", "super::", "self::"] {
        for (at, _) in code.match_indices(start) {
            let before = code[..at].chars().last();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let at = code[..at].chars().count();
            let mut base: Vec<String> = match start {
                "crate::" => Vec::new(),
                _ => here.to_vec(),
            };
            let mut i = at;
            if start == "crate::" {
                i += "crate::".len();
            }
            // super::super:: … climbs one module each.
            loop {
                let rest: String = chars[i..chars.len().min(i + 7)].iter().collect();
                if rest.starts_with("super::") {
                    base.pop();
                    i += 7;
                } else if rest.starts_with("self::") {
                    i += 6;
                } else {
                    break;
                }
            }
            group(&chars, &mut i, base, &mut out);
        }
    }
    out
}

/// Reads one path (or `{…}` group of paths) at `chars[*i..]` onto `base`.
fn group(chars: &[char], i: &mut usize, mut base: Vec<String>, out: &mut Vec<Vec<String>>) {
    let ident = |i: &mut usize| -> String {
        let mut s = String::new();
        while *i < chars.len() && (chars[*i].is_alphanumeric() || chars[*i] == '_') {
            s.push(chars[*i]);
            *i += 1;
        }
        s
    };
    loop {
        while *i < chars.len() && chars[*i].is_whitespace() {
            *i += 1;
        }
        if chars.get(*i) == Some(&'{') {
            *i += 1;
            loop {
                group(chars, i, base.clone(), out);
                while *i < chars.len() && chars[*i].is_whitespace() {
                    *i += 1;
                }
                match chars.get(*i) {
                    Some(',') => *i += 1,
                    Some('}') => {
                        *i += 1;
                        return;
                    }
                    _ => return,
                }
                while *i < chars.len() && chars[*i].is_whitespace() {
                    *i += 1;
                }
                if chars.get(*i) == Some(&'}') {
                    *i += 1;
                    return;
                }
            }
        }
        let name = ident(i);
        if name.is_empty() {
            out.push(base);
            return;
        }
        base.push(name);
        if chars.get(*i) == Some(&':') && chars.get(*i + 1) == Some(&':') {
            *i += 2;
        } else {
            out.push(base);
            return;
        }
    }
}

/// Which files of src/ each file names (a file's own module and its ancestors' mod.rs left
/// out, as a child naming its parent's items is not a dependency between siblings).
fn file_graph() -> BTreeMap<PathBuf, std::collections::BTreeSet<PathBuf>> {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut graph = BTreeMap::new();
    for f in &files {
        let here = module_path(f);
        let code = code_only(&std::fs::read_to_string(f).expect("read"));
        let mut targets = std::collections::BTreeSet::new();
        for path in named_paths(&code, &here) {
            let Some(to) = file_of(&path) else { continue };
            let to_module = module_path(&to);
            let ancestor = here.starts_with(&to_module);
            if &to != f && !ancestor {
                targets.insert(to);
            }
        }
        graph.insert(f.clone(), targets);
    }
    graph
}

/// The circles of `graph`: each a list of files where each names the next and the last the first.
fn circles(graph: &BTreeMap<PathBuf, std::collections::BTreeSet<PathBuf>>) -> Vec<Vec<PathBuf>> {
    // Tarjan's strongly connected components; a component of more than one file is a circle.
    struct State<'a> {
        graph: &'a BTreeMap<PathBuf, std::collections::BTreeSet<PathBuf>>,
        index: BTreeMap<&'a PathBuf, usize>,
        low: BTreeMap<&'a PathBuf, usize>,
        stack: Vec<&'a PathBuf>,
        on: std::collections::BTreeSet<&'a PathBuf>,
        out: Vec<Vec<PathBuf>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a PathBuf) {
        let n = s.index.len();
        s.index.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on.insert(v);
        for w in s.graph.get(v).into_iter().flatten() {
            if !s.index.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(lw);
            } else if s.on.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on.remove(w);
                component.push(w.clone());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                s.out.push(component);
            }
        }
    }
    let mut s = State {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: std::collections::BTreeSet::new(),
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.out
}

#[test]
fn no_two_files_name_each_other_round_a_circle() {
    let graph = file_graph();
    let edges: usize = graph.values().map(|t| t.len()).sum();
    let shown = |c: &Vec<PathBuf>| -> String {
        let names: Vec<String> = c
            .iter()
            .map(|p| p.strip_prefix(src()).expect("under src").display().to_string())
            .collect();
        names.join(" <-> ")
    };
    let found: Vec<String> = circles(&graph).iter().map(shown).collect();
    println!(
        "file graph: {} files, {edges} file-to-file imports, {} circles",
        graph.len(),
        found.len()
    );
    assert!(
        found.is_empty(),
        "files that import each other round a circle:\n{}",
        found.join("\n")
    );
    assert!(edges > 200, "the check found too few imports: {edges}");
}

#[test]
fn the_circle_check_reads_groups_and_climbs() {
    let here = vec!["cmd".to_string(), "games".to_string()];
    let code = code_only(
        "use super::sim::{RunConfig, check};\nuse crate::{chip::Coord, rl::{ppo::X, env}};\nlet y = super::super::engine::E;",
    );
    let paths = named_paths(&code, &here);
    let has = |p: &[&str]| paths.iter().any(|q| q.iter().map(String::as_str).eq(p.iter().copied()));
    assert!(
        has(&["cmd", "sim", "RunConfig"]) && has(&["cmd", "sim", "check"]),
        "{paths:?}"
    );
    assert!(
        has(&["chip", "Coord"]) && has(&["rl", "ppo", "X"]) && has(&["rl", "env"]),
        "{paths:?}"
    );
    assert!(has(&["engine", "E"]), "{paths:?}");
    let mut g = BTreeMap::new();
    let (a, b, c) = (PathBuf::from("a"), PathBuf::from("b"), PathBuf::from("c"));
    g.insert(a.clone(), [b.clone()].into());
    g.insert(b.clone(), [c.clone()].into());
    g.insert(c.clone(), [a.clone()].into());
    assert_eq!(circles(&g).len(), 1);
    g.insert(c.clone(), Default::default());
    assert!(circles(&g).is_empty());
}
