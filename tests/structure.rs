//! The layout rules a porter relies on: no import cycle between the modules
//! of either crate, and no source file over 900 lines.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const MAX_LINES: usize = 900;

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).expect("source folder").map(|e| e.unwrap().path()).collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// `src/a/b.rs` and `src/a/b/mod.rs` → `["a", "b"]`; `lib.rs` → `[]`.
fn module_path(root: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(root).unwrap().with_extension("");
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    if matches!(parts.last().map(String::as_str), Some("mod" | "lib")) {
        parts.pop();
    }
    parts
}

/// The text without comments (doc comments name paths they do not import).
fn code_of(text: &str) -> String {
    text.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

/// The paths after each `crate::` / `super::` (brace groups expanded one level),
/// as (is_super, segments).
fn referenced_paths(code: &str) -> Vec<(bool, Vec<String>)> {
    let mut found = Vec::new();
    for (key, is_super) in [("crate::", false), ("super::", true)] {
        let mut rest = code;
        while let Some(at) = rest.find(key) {
            let before = rest[..at].chars().last();
            rest = &rest[at + key.len()..];
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue; // part of a longer path (`super::super::`, `fdscs_kernels::…`)
            }
            let mut heads: Vec<String> = Vec::new();
            if let Some(group) = rest.strip_prefix('{') {
                let end = group.find('}').unwrap_or(group.len());
                heads.extend(group[..end].split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()));
            } else {
                let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).unwrap_or(rest.len());
                heads.push(rest[..end].to_string());
            }
            for head in heads {
                let segments: Vec<String> =
                    head.split("::").map(|s| s.trim().to_string()).take_while(|s| !s.is_empty() && s != "{").collect();
                if !segments.is_empty() {
                    found.push((is_super, segments));
                }
            }
        }
    }
    found
}

/// Edges module → module (to the longest module prefix of each referenced
/// path), leaving out a module's own descendants (declared and re-exported
/// there) and the crate root's re-exports, resolved to where they point.
fn module_graph(root: &Path) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let mut files = Vec::new();
    rust_files(root, &mut files);
    let modules: BTreeMap<Vec<String>, String> = files
        .iter()
        .filter(|f| !f.ends_with("main.rs") && !f.starts_with(root.join("cli")) && !f.starts_with(root.join("bin")))
        .map(|f| (module_path(root, f), code_of(&std::fs::read_to_string(f).unwrap())))
        .collect();
    // `pub use module::{Name, …}` at the root: `crate::Name` depends on `module`.
    let mut root_names = BTreeMap::new();
    for line in modules[&Vec::new()].split(';') {
        if let Some(rest) = line.trim().strip_prefix("pub use ") {
            let (module, names) = rest.split_once("::").unwrap_or((rest, ""));
            for name in names.trim_matches(|c| c == '{' || c == '}' || c == ' ').split(',') {
                root_names.insert(name.trim().to_string(), vec![module.trim().to_string()]);
            }
        }
    }
    let mut graph = BTreeMap::new();
    for (module, code) in &modules {
        let mut deps = BTreeSet::new();
        for (is_super, segments) in referenced_paths(code) {
            let mut path = if is_super { module[..module.len().saturating_sub(1)].to_vec() } else { Vec::new() };
            path.extend(segments);
            if let Some(target) = (!is_super && path.len() == 1).then(|| root_names.get(&path[0])).flatten() {
                path = target.clone();
            }
            let target = (0..=path.len()).rev().map(|n| path[..n].to_vec()).find(|p| modules.contains_key(p));
            if let Some(t) = target.filter(|t| t != module && !t.starts_with(module)) {
                deps.insert(t);
            }
        }
        graph.insert(module.clone(), deps);
    }
    graph
}

/// One cycle of `graph`, if it has any.
fn find_cycle(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Option<Vec<String>> {
    fn visit(
        node: &Vec<String>,
        graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        state: &mut BTreeMap<Vec<String>, u8>,
        stack: &mut Vec<Vec<String>>,
    ) -> Option<Vec<String>> {
        state.insert(node.clone(), 1);
        stack.push(node.clone());
        for next in &graph[node] {
            match state.get(next).copied().unwrap_or(0) {
                1 => {
                    let from = stack.iter().position(|n| n == next).unwrap();
                    let mut cycle: Vec<String> = stack[from..].iter().map(|m| m.join("::")).collect();
                    cycle.push(next.join("::"));
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(next, graph, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(node.clone(), 2);
        None
    }
    let mut state = BTreeMap::new();
    graph.keys().find_map(|n| {
        if state.get(n).copied().unwrap_or(0) == 0 { visit(n, graph, &mut state, &mut Vec::new()) } else { None }
    })
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn neither_crate_has_an_import_cycle() {
    for root in ["src", "kernels/src"] {
        let graph = module_graph(&repo().join(root));
        assert!(graph.len() > 5, "{root}: the module graph was read ({} modules)", graph.len());
        if let Some(cycle) = find_cycle(&graph) {
            panic!("{root}: import cycle {}", cycle.join(" -> "));
        }
    }
}

#[test]
fn the_cycle_check_sees_a_cycle() {
    // A guard on the checker itself: two modules that use each other.
    let dir = std::env::temp_dir().join(format!("fdscs-structure-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("lib.rs"), "mod a;\nmod b;\npub use a::{A};\n").unwrap();
    std::fs::write(dir.join("a.rs"), "use crate::b::B;\npub struct A;\n").unwrap();
    std::fs::write(dir.join("b.rs"), "// crate::a in a comment is no import\npub struct B(crate::A);\n").unwrap();
    let cycle = find_cycle(&module_graph(&dir));
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(cycle.map(|c| c.join(" -> ")), Some("a -> b -> a".to_string()));
}

#[test]
fn no_source_file_is_over_900_lines() {
    let mut files = Vec::new();
    for dir in ["src", "kernels/src", "kernels/tests", "capi/src", "capi/tests", "python/src", "tests", "benches"] {
        let dir = repo().join(dir);
        if dir.exists() {
            rust_files(&dir, &mut files);
        }
    }
    assert!(files.len() > 30, "the sources were found ({})", files.len());
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let lines = std::fs::read_to_string(f).unwrap().lines().count();
            (lines > MAX_LINES).then(|| format!("{} ({lines} lines)", f.display()))
        })
        .collect();
    assert!(long.is_empty(), "over {MAX_LINES} lines: {long:?}");
}
