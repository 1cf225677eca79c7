//! The rules of the house (`docs/architecture.md`), checked on the source itself: no
//! circle of files importing each other in any crate, no crate with more than a third of
//! the lines, no source file over 1,000 lines and no function over 150 (tests aside).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn crates_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// A file's lines before its unit tests (`#[cfg(test)]` at the start of a line).
fn non_test(text: &str) -> Vec<&str> {
    text.lines()
        .take_while(|l| !l.starts_with("#[cfg(test)]"))
        .collect()
}

/// A crate's source files by module path (`lib.rs` and `main.rs` are the root,
/// `a/mod.rs` is `a`).
fn modules(src: &Path) -> BTreeMap<Vec<String>, String> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files
        .into_iter()
        .map(|f| {
            let rel = f.strip_prefix(src).unwrap().with_extension("");
            let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
            if matches!(parts.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                parts.pop();
            }
            (parts, std::fs::read_to_string(&f).unwrap())
        })
        .collect()
}

/// The module paths a file names: `crate::a::b`, `super::x`, and `use child::` in a
/// module of its children. A path names the longest module it starts with.
fn imports(module: &[String], text: &str, known: &BTreeSet<Vec<String>>) -> BTreeSet<Vec<String>> {
    let mut out = BTreeSet::new();
    let longest = |path: Vec<String>, out: &mut BTreeSet<Vec<String>>| {
        for k in (1..=path.len()).rev() {
            if known.contains(&path[..k]) {
                out.insert(path[..k].to_vec());
                return;
            }
        }
    };
    let words = |rest: &str| -> Vec<String> {
        rest.split("::")
            .map(|w| {
                w.chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect::<String>()
            })
            .take_while(|w| !w.is_empty() && w.chars().next().is_some_and(|c| c.is_ascii_lowercase()))
            .collect()
    };
    for (i, _) in text.match_indices("crate::") {
        let before = text[..i].chars().last();
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') {
            continue;
        }
        longest(words(&text[i + 7..]), &mut out);
    }
    for (i, _) in text.match_indices("super::") {
        let mut path: Vec<String> = module[..module.len().saturating_sub(1)].to_vec();
        path.extend(words(&text[i + 7..]));
        longest(path, &mut out);
    }
    for line in text.lines() {
        let l = line.trim_start().trim_start_matches("pub ");
        if let Some(rest) = l.strip_prefix("use ") {
            let mut path = module.to_vec();
            path.extend(words(rest));
            if path.len() > module.len() {
                longest(path, &mut out);
            }
        }
    }
    out.remove(module);
    out
}

/// The circles of a graph (strongly connected parts of more than one node).
fn circles(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<String>> {
    let reach = |from: &Vec<String>| {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.clone()];
        while let Some(n) = todo.pop() {
            for m in graph.get(&n).into_iter().flatten() {
                if seen.insert(m.clone()) {
                    todo.push(m.clone());
                }
            }
        }
        seen
    };
    let all: BTreeMap<_, _> = graph.keys().map(|k| (k.clone(), reach(k))).collect();
    let mut out: Vec<Vec<String>> = Vec::new();
    for (a, ra) in &all {
        let circle: Vec<String> = all
            .iter()
            .filter(|(b, rb)| *b != a && ra.contains(*b) && rb.contains(a))
            .map(|(b, _)| b.join("::"))
            .collect();
        if !circle.is_empty() {
            let mut c = circle;
            c.push(a.join("::"));
            c.sort();
            if !out.contains(&c) {
                out.push(c);
            }
        }
    }
    out
}

#[test]
fn no_circle_of_files_in_any_crate() {
    let mut found = Vec::new();
    for c in std::fs::read_dir(crates_dir()).unwrap().flatten() {
        let mods = modules(&c.path().join("src"));
        let known: BTreeSet<Vec<String>> = mods.keys().cloned().collect();
        let graph: BTreeMap<_, _> = mods
            .iter()
            .map(|(m, text)| (m.clone(), imports(m, text, &known)))
            .collect();
        for circle in circles(&graph) {
            found.push(format!(
                "{}: {}",
                c.file_name().to_string_lossy(),
                circle.join(" <-> ")
            ));
        }
    }
    assert!(found.is_empty(), "files that import each other: {found:#?}");
}

#[test]
fn the_import_reader_finds_a_circle() {
    // The checker itself: two files naming each other are a circle, a chain is none.
    let known: BTreeSet<Vec<String>> = [vec!["a".to_string()], vec!["b".to_string()]].into();
    let a = imports(&["a".into()], "use crate::b::Thing;", &known);
    let b = imports(&["b".into()], "fn f() { crate::a::g() }", &known);
    let graph: BTreeMap<_, _> = [(vec!["a".to_string()], a.clone()), (vec!["b".to_string()], b)].into();
    assert_eq!(circles(&graph).len(), 1);
    let chain: BTreeMap<_, _> = [
        (vec!["a".to_string()], a),
        (vec!["b".to_string()], BTreeSet::new()),
    ]
    .into();
    assert!(circles(&chain).is_empty());
}

/// Every crate's non-test source lines.
fn crate_lines() -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for c in std::fs::read_dir(crates_dir()).unwrap().flatten() {
        let mut files = Vec::new();
        rust_files(&c.path().join("src"), &mut files);
        let n = files
            .iter()
            .map(|f| non_test(&std::fs::read_to_string(f).unwrap()).len())
            .sum();
        out.insert(c.file_name().to_string_lossy().into_owned(), n);
    }
    out
}

#[test]
fn no_crate_holds_more_than_a_third_of_the_lines() {
    let lines = crate_lines();
    let total: usize = lines.values().sum();
    let heavy: Vec<_> = lines.iter().filter(|(_, n)| **n * 3 > total).collect();
    assert!(heavy.is_empty(), "of {total} lines: {heavy:?}");
}

/// Functions of a file's non-test lines with their lengths: from `fn` to the `}` at the
/// same indent.
fn functions(lines: &[&str]) -> Vec<(String, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i];
        let indent = l.len() - l.trim_start().len();
        let t = l.trim_start();
        let t = t
            .strip_prefix("pub(crate) ")
            .or(t.strip_prefix("pub(super) "))
            .or(t.strip_prefix("pub "))
            .unwrap_or(t);
        let t = t.strip_prefix("async ").or(t.strip_prefix("const ")).unwrap_or(t);
        if let Some(rest) = t.strip_prefix("fn ") {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            let close = format!("{}}}", " ".repeat(indent));
            let end = (i + 1..lines.len()).find(|&j| lines[j].trim_end() == close);
            if let Some(end) = end {
                out.push((name, end - i + 1));
                i = end;
            }
        }
        i += 1;
    }
    out
}

#[test]
fn no_source_file_over_1000_lines_nor_function_over_150() {
    let (mut long_files, mut long_fns) = (BTreeSet::new(), BTreeSet::new());
    for c in std::fs::read_dir(crates_dir()).unwrap().flatten() {
        let mut files = Vec::new();
        rust_files(&c.path().join("src"), &mut files);
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            let lines = non_test(&text);
            let name = f
                .strip_prefix(crates_dir())
                .unwrap()
                .to_string_lossy()
                .into_owned();
            if lines.len() > 1000 {
                long_files.insert(name.clone());
            }
            for (func, n) in functions(&lines) {
                if n > 150 {
                    long_fns.insert(format!("{name}::{func}"));
                }
            }
        }
    }
    assert!(
        long_files.is_empty(),
        "source files over 1,000 lines (tests aside): {long_files:?}"
    );
    assert!(long_fns.is_empty(), "functions over 150 lines: {long_fns:?}");
}

#[test]
fn function_lengths_are_read_from_fn_to_its_closing_brace() {
    let text = "fn a() {\n    x\n}\n    pub async fn b(&self) {\n        y\n        z\n    }\n";
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(functions(&lines), [("a".to_string(), 3), ("b".to_string(), 4)]);
}
