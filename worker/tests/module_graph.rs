//! The worker's module graph has no cycle, and its dependencies point away from the doors.
//!
//! `modules_import_no_cycle` reads every file of `worker/src`, strips comments (doc links are
//! not dependencies), string and char literals, and collects the paths the code names:
//! `crate::m` and `crate::{m, ..}` (in `use` statements and in paths alike) give an edge from
//! the file's top-level module to `m`; inside a module directory, `super::f`, `super::{f, ..}`
//! and `crate::dir::f` give an edge from file to sibling file `f`. Test code counts like any
//! other (a method's tests that went through the registry would make a cycle too). `lib.rs`
//! and a directory's `mod.rs` are the places that declare and re-export modules, so they are no
//! nodes: a `super::Name` that is no sibling file is a name of `mod.rs` and gives no edge.
//!
//! `normal_dependencies_know_no_doors` parses `worker/Cargo.toml` by hand (the section headers
//! and the keys under them; no `cargo tree`, no toml crate): no normal dependency of
//! `calib-worker` (`[dependencies]`, `[dependencies.x]`, `[target.*.dependencies]`) is a crate
//! of JSON, SQL, HTTP, gRPC or an async runtime. Dev-dependencies may be (tests use serde_json).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The `.rs` files under `dir`, as paths relative to `src`, sorted.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p.strip_prefix(src()).unwrap().to_path_buf());
        }
    }
}

/// The code of a Rust file with comments removed and string and char literals emptied.
fn code_only(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < c.len() {
        let at = |i: usize, k: usize| c.get(i + k).copied().unwrap_or('\0');
        if c[i] == '/' && at(i, 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if c[i] == '/' && at(i, 1) == '*' {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && at(i, 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(i, 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            out.push(' ');
        } else if c[i] == 'r'
            && (at(i, 1) == '"' || (at(i, 1) == '#' && (at(i, 2) == '"' || at(i, 2) == '#')))
            && !(i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '_'))
        {
            // Raw string r#"..."#.
            let mut hashes = 0;
            i += 1;
            while c[i] == '#' {
                hashes += 1;
                i += 1;
            }
            i += 1;
            loop {
                if c[i] == '"' && (0..hashes).all(|k| c.get(i + 1 + k) == Some(&'#')) {
                    i += 1 + hashes;
                    break;
                }
                i += 1;
            }
            out.push_str("\"\"");
        } else if c[i] == '"' {
            i += 1;
            while c[i] != '"' {
                i += if c[i] == '\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if c[i] == '\'' && at(i, 1) == '\\' {
            i += 2;
            while c[i] != '\'' {
                i += 1;
            }
            i += 1;
            out.push_str("' '");
        } else if c[i] == '\'' && at(i, 2) == '\'' {
            i += 3;
            out.push_str("' '");
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

fn is_ident(ch: char) -> bool {
    ch.is_alphanumeric() || ch == '_'
}

/// The first path segments after each `<prefix>::` in `code` (a `<prefix>::{a::x, b}` group
/// gives `a` and `b`), where `prefix` is a whole word.
fn segments_after(code: &str, prefix: &str) -> Vec<String> {
    let pat = format!("{prefix}::");
    let mut found = Vec::new();
    let mut from = 0;
    while let Some(k) = code[from..].find(&pat) {
        let start = from + k;
        from = start + pat.len();
        if code[..start].chars().next_back().is_some_and(is_ident) {
            continue; // e.g. `$crate::` or `my_crate::`
        }
        let rest = code[from..].trim_start();
        if let Some(group) = rest.strip_prefix('{') {
            // Each item at depth 0 of the group: its first identifier.
            let mut depth = 0;
            let mut item_start = true;
            let mut word = String::new();
            for ch in group.chars() {
                match ch {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => item_start = true,
                    _ => {}
                }
                if item_start && is_ident(ch) {
                    word.push(ch);
                } else if item_start && !word.is_empty() {
                    found.push(std::mem::take(&mut word));
                    item_start = false;
                }
            }
            if !word.is_empty() {
                found.push(word);
            }
        } else {
            let word: String = rest.chars().take_while(|&ch| is_ident(ch)).collect();
            if !word.is_empty() {
                found.push(word);
            }
        }
    }
    found.retain(|w| w != "self" && w != "super" && w != "crate");
    found
}

/// `code` (from [`code_only`]) without its inline test modules (`#[cfg(test)] mod name { .. }`).
fn without_test_modules(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(k) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..k]);
        let after = &rest[k + "#[cfg(test)]".len()..];
        let t = after.trim_start();
        let is_inline_mod = t.starts_with("mod ")
            && t.find('{')
                .is_some_and(|b| t.find(';').is_none_or(|s| b < s));
        if !is_inline_mod {
            out.push_str("#[cfg(test)]");
            rest = after;
            continue;
        }
        let open = after.find('{').unwrap();
        let mut depth = 0;
        let mut end = after.len();
        for (i, ch) in after[open..].char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + i + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

type Graph = BTreeMap<String, BTreeSet<String>>;

/// A cycle of `g` as its nodes in order (the first repeated at the end), if there is one.
fn find_cycle(g: &Graph) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done,
    }
    fn visit(
        n: &str,
        g: &Graph,
        mark: &mut BTreeMap<String, Mark>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        mark.insert(n.to_string(), Mark::Open);
        stack.push(n.to_string());
        for m in g.get(n).into_iter().flatten() {
            match mark.get(m).copied().unwrap_or(Mark::New) {
                Mark::Open => {
                    let at = stack.iter().position(|s| s == m).unwrap();
                    let mut cycle = stack[at..].to_vec();
                    cycle.push(m.clone());
                    return Some(cycle);
                }
                Mark::New => {
                    if let Some(c) = visit(m, g, mark, stack) {
                        return Some(c);
                    }
                }
                Mark::Done => {}
            }
        }
        stack.pop();
        mark.insert(n.to_string(), Mark::Done);
        None
    }
    let mut mark = BTreeMap::new();
    for n in g.keys() {
        if mark.get(n).copied().unwrap_or(Mark::New) == Mark::New
            && let Some(c) = visit(n, g, &mut mark, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

/// The module graph of the crate (nodes: top-level modules) and of each module directory
/// (nodes: `dir/file`), from the files under `src`.
fn graphs() -> (Graph, BTreeMap<String, Graph>) {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let top_of = |p: &Path| -> String {
        let first = p.components().next().unwrap().as_os_str().to_str().unwrap();
        first.trim_end_matches(".rs").to_string()
    };
    let tops: BTreeSet<String> = files.iter().map(|p| top_of(p)).collect();
    let mut top = Graph::new();
    let mut dirs: BTreeMap<String, Graph> = BTreeMap::new();
    for f in &files {
        let code = code_only(&std::fs::read_to_string(src().join(f)).unwrap());
        let me = top_of(f);
        if me == "lib" {
            continue;
        }
        let deps = top.entry(me.clone()).or_default();
        for m in segments_after(&code, "crate") {
            if m != me && tops.contains(&m) {
                deps.insert(m);
            }
        }
        // Files inside a module directory (`dir/file.rs`; `mod.rs` is no node).
        let parts: Vec<&str> = f.iter().map(|s| s.to_str().unwrap()).collect();
        if parts.len() != 2 || parts[1] == "mod.rs" {
            continue;
        }
        let dir = parts[0];
        let file = parts[1].trim_end_matches(".rs");
        let siblings: BTreeSet<String> = files
            .iter()
            .filter_map(|g| {
                let gp: Vec<&str> = g.iter().map(|s| s.to_str().unwrap()).collect();
                (gp.len() == 2 && gp[0] == dir && gp[1] != "mod.rs")
                    .then(|| gp[1].trim_end_matches(".rs").to_string())
            })
            .collect();
        // A file's inline unit tests may use its siblings (a component's tests use the whole
        // engine's parameters); test files (`tests.rs`) have no dependents anyway.
        let code = without_test_modules(&code);
        let mut named = segments_after(&code, "super");
        named.extend(segments_after(&code, &format!("crate::{dir}")));
        let node = dirs
            .entry(dir.to_string())
            .or_default()
            .entry(format!("{dir}/{file}"))
            .or_default();
        for s in named {
            if s != file && siblings.contains(&s) {
                node.insert(format!("{dir}/{s}"));
            }
        }
    }
    (top, dirs)
}

#[test]
fn modules_import_no_cycle() {
    let (top, dirs) = graphs();
    // The reader sees the registry and the methods (a broken reader would pass vacuously).
    assert!(
        top["job"].contains("qss") && top["qss"].contains("method"),
        "{top:?}"
    );
    assert!(
        dirs["optimize"]["optimize/run"].contains("optimize/solver"),
        "{dirs:?}"
    );
    if let Some(c) = find_cycle(&top) {
        panic!(
            "import cycle between modules of worker/src: {}",
            c.join(" -> ")
        );
    }
    let mut cyclic = Vec::new();
    for (dir, g) in &dirs {
        if let Some(c) = find_cycle(g) {
            cyclic.push(format!("worker/src/{dir}: {}", c.join(" -> ")));
        }
    }
    assert!(
        cyclic.is_empty(),
        "import cycles between files:\n{}",
        cyclic.join("\n")
    );
}

#[test]
fn methods_never_name_the_registry() {
    let (top, _) = graphs();
    // Each kind's module is named as the kind.
    for method in calib_worker::job::JobKind::ALL.iter().map(|k| k.as_str()) {
        assert!(
            !top[method].contains("job"),
            "{method} names crate::job: {:?}",
            top[method]
        );
    }
}

#[test]
fn the_reader_finds_paths_in_code_only() {
    let code = code_only(
        "use crate::{a::X, b::{Y, Z}, self};\n// crate::c\n/// [`crate::d`]\n\
         let s = \"crate::e\"; let r = r#\"crate::f\"#; let q = '\"'; let l: &'static str;\n\
         fn g() { crate::h::go(); super::i::j(); } /* crate::k */",
    );
    assert_eq!(segments_after(&code, "crate"), ["a", "b", "h"]);
    assert_eq!(segments_after(&code, "super"), ["i"]);
    let stripped = without_test_modules(
        "use a::b;\n#[cfg(test)]\nmod tests;\n#[cfg(test)]\nmod tests {\n use crate::x; fn f() { {} }\n}\nuse crate::y;",
    );
    assert_eq!(segments_after(&stripped, "crate"), ["y"]);
    assert!(stripped.contains("mod tests;"));
    let mut g = Graph::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    assert_eq!(find_cycle(&g), None);
    g.entry("c".into()).or_default().insert("a".into());
    assert_eq!(find_cycle(&g).unwrap(), ["a", "b", "c", "a"]);
}

/// The crates `calib-worker` must not depend on (normal dependencies).
const DOORS: &[&str] = &["serde_json", "sqlx", "axum", "tonic", "tokio", "hyper"];

/// The names of the normal dependencies in a Cargo.toml text.
fn normal_dependencies(toml: &str) -> Vec<String> {
    let mut deps = Vec::new();
    let mut in_deps = false;
    for line in toml.lines().map(str::trim) {
        if let Some(header) = line.strip_prefix('[') {
            let header = header.trim_end_matches(']').trim();
            // `[dependencies]`, `[target.'cfg(..)'.dependencies]`, or a table `[dependencies.x]`.
            let target_deps = header.starts_with("target.") && header.ends_with(".dependencies");
            if let Some(name) = header.strip_prefix("dependencies.") {
                deps.push(name.trim().to_string());
                in_deps = false;
            } else {
                in_deps = header == "dependencies" || target_deps;
            }
            continue;
        }
        if in_deps && !line.is_empty() && !line.starts_with('#') {
            let key: String = line
                .chars()
                .take_while(|&ch| ch != '=' && ch != '.')
                .collect();
            deps.push(key.trim().trim_matches('"').to_string());
        }
    }
    deps
}

#[test]
fn normal_dependencies_know_no_doors() {
    let toml =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml")).unwrap();
    let deps = normal_dependencies(&toml);
    assert!(
        deps.contains(&"serde".to_string()),
        "the parser reads [dependencies]: {deps:?}"
    );
    for d in &deps {
        assert!(
            !DOORS.contains(&d.as_str()),
            "calib-worker depends on `{d}`: the worker knows no JSON, SQL, HTTP, gRPC or async runtime"
        );
    }
    // The parser sees every form of a normal dependency, and not the dev-dependencies.
    let sample = "[dependencies]\nserde.workspace = true\n[target.'cfg(unix)'.dependencies]\n\
                  tokio = \"1\"\n[dependencies.hyper]\nversion = \"1\"\n[dev-dependencies]\n\
                  serde_json = \"1\"\n";
    assert_eq!(normal_dependencies(sample), ["serde", "tokio", "hyper"]);
}
