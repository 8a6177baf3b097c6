//! The server's modules depend on each other one way: no import cycle among
//! the top-level modules of `server/src` (ARCHITECTURE.md, "Layers"). Reads
//! every `crate::` path of the sources, outside `#[cfg(test)]` modules and
//! comments; `cargo test -p mapbench --test integration layers` runs it.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Folders whose modules are layers' nodes of their own: `app/intake.rs` is
/// `app::intake`, so that a cycle among the use cases shows too.
const NESTED: [&str; 1] = ["app"];

/// The module a source file belongs to: the top-level one (`http/web/mod.rs`
/// is `http`), or the child of a folder of `NESTED` (`app/boards.rs` is `app::boards`).
fn module_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap();
    let mut names = rel.components().map(|c| c.as_os_str().to_string_lossy().trim_end_matches(".rs").to_owned());
    let first = names.next().unwrap();
    match names.next() {
        Some(child) if NESTED.contains(&first.as_str()) && child != "mod" => format!("{first}::{child}"),
        _ => first,
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of a file without its inline test module (`#[cfg(test)] mod
/// tests { .. }`, the file's tail by this project's habit) and without comments.
fn code_of(text: &str) -> String {
    let inline_tests = text.match_indices("#[cfg(test)]").map(|(at, _)| at).find(|&at| {
        let rest = text[at + "#[cfg(test)]".len()..].trim_start();
        rest.strip_prefix("mod ").and_then(|r| r.lines().next()).is_some_and(|line| line.trim_end().ends_with('{'))
    });
    let end = inline_tests.unwrap_or(text.len());
    text[..end].lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

/// The names at the first level of a path's tail: `db::x` is `db`,
/// `{db, queue::y}` is `db` and `queue`; a name of `NESTED` takes its child
/// (`app::boards::load` is `app::boards`, `app::{intake, suites}` both).
fn names_of(after: &str, refs: &mut BTreeSet<String>) {
    let ident = |s: &str| s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>();
    let name = |at: &str, refs: &mut BTreeSet<String>| {
        let first = ident(at);
        match at[first.len()..].strip_prefix("::") {
            Some(child) if NESTED.contains(&first.as_str()) => {
                let mut children = BTreeSet::new();
                names_of(child, &mut children);
                if children.is_empty() || children.contains("self") {
                    refs.insert(first.clone());
                }
                refs.extend(children.into_iter().filter(|c| c != "self").map(|c| format!("{first}::{c}")));
            }
            _ => {
                refs.insert(first);
            }
        }
    };
    if let Some(group) = after.strip_prefix('{') {
        let mut depth = 0;
        let mut start = true;
        for (i, c) in group.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => break,
                '}' => depth -= 1,
                ',' if depth == 0 => start = true,
                c if start && !c.is_whitespace() => {
                    name(&group[i..], refs);
                    start = false;
                }
                _ => {}
            }
        }
    } else {
        name(after, refs);
    }
}

/// The modules named by `crate::` paths: `crate::db::x`, `crate::{db, queue::y}`, `crate::app::intake::z`.
fn crate_refs(code: &str) -> BTreeSet<String> {
    let mut refs = BTreeSet::new();
    let mut rest = code;
    while let Some(at) = rest.find("crate::") {
        let after = &rest[at + "crate::".len()..];
        names_of(after, &mut refs);
        rest = after;
    }
    refs.retain(|r| !r.is_empty());
    refs
}

/// Each module's dependencies on the other top-level modules.
fn dependencies() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut deps: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in files.iter().filter(|f| !f.ends_with("main.rs") && !f.ends_with("lib.rs")) {
        let module = module_of(&src, file);
        let text = std::fs::read_to_string(file).unwrap();
        let refs = crate_refs(&code_of(&text));
        let entry = deps.entry(module.clone()).or_default();
        entry.extend(refs.into_iter().filter(|r| *r != module));
    }
    // Names that are items of lib.rs, not modules.
    let modules: BTreeSet<String> = deps.keys().cloned().collect();
    for d in deps.values_mut() {
        d.retain(|r| modules.contains(r));
    }
    deps
}

/// The cycles: each strongly connected group of more than one module (Tarjan's algorithm).
fn cycles(deps: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct State<'a> {
        deps: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on_stack: BTreeSet<&'a str>,
        groups: Vec<Vec<String>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a str) {
        let i = s.index.len();
        s.index.insert(v, i);
        s.low.insert(v, i);
        s.stack.push(v);
        s.on_stack.insert(v);
        for w in s.deps.get(v).into_iter().flatten() {
            let w = w.as_str();
            if !s.index.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if s.on_stack.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut group = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                group.push(w.to_owned());
                if w == v {
                    break;
                }
            }
            if group.len() > 1 {
                group.sort();
                s.groups.push(group);
            }
        }
    }
    let mut s = State {
        deps,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        groups: Vec::new(),
    };
    for v in deps.keys() {
        if !s.index.contains_key(v.as_str()) {
            visit(&mut s, v);
        }
    }
    s.groups
}

#[test]
fn the_parser_reads_paths_and_groups() {
    let refs = crate_refs(
        "use crate::db::{self, Pool};\nuse crate::{queue, http::{a, b}, metrics};\nlet x = crate::text::check(y);\n\
         use crate::app::boards::{self, Listing};\nuse crate::app::{intake, suites::x};\nuse crate::app;",
    );
    let want: BTreeSet<String> =
        ["db", "queue", "http", "metrics", "text", "app::boards", "app::intake", "app::suites", "app"]
            .map(String::from)
            .into();
    assert_eq!(refs, want);
    let deps: BTreeMap<String, BTreeSet<String>> = [
        ("a".to_owned(), ["b".to_owned()].into()),
        ("b".to_owned(), ["c".to_owned()].into()),
        ("c".to_owned(), ["a".to_owned()].into()),
        ("d".to_owned(), ["a".to_owned()].into()),
    ]
    .into();
    assert_eq!(cycles(&deps), vec![vec!["a".to_owned(), "b".to_owned(), "c".to_owned()]]);
}

#[test]
fn the_servers_modules_have_no_import_cycle() {
    let deps = dependencies();
    assert!(deps.len() > 10, "read {} modules", deps.len());
    let found = cycles(&deps);
    let shown: Vec<String> = found
        .iter()
        .map(|group| {
            let edges: Vec<String> = group
                .iter()
                .flat_map(|m| deps[m].iter().filter(|d| group.contains(d)).map(move |d| format!("{m} -> {d}")))
                .collect();
            format!("{{{}}}: {}", group.join(", "), edges.join(", "))
        })
        .collect();
    assert!(found.is_empty(), "import cycles among the server's modules:\n{}", shown.join("\n"));
}

/// The database layer's writers take the caller's transaction (`&mut Tx`)
/// and never open or commit one: the use case that calls them decides what
/// commits together (ARCHITECTURE.md, "Layers"). Only `db/backend.rs` makes
/// and ends transactions, and `db/mod.rs` names its opener for the callers.
#[test]
fn the_database_layer_never_commits() {
    let db = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/db");
    let mut files = Vec::new();
    rust_files(&db, &mut files);
    let mut found = Vec::new();
    for file in files.iter().filter(|f| !f.ends_with("backend.rs")) {
        let code = code_of(&std::fs::read_to_string(file).unwrap());
        for (n, line) in code.lines().enumerate() {
            // The opener itself, in mod.rs, is the one exception.
            let opener = ["pub async fn write_tx(db: &Pool)", "db.write_tx().await"].iter().any(|o| line.contains(o));
            let opens = line.contains("write_tx(") && !opener;
            if opens || line.contains(".commit()") || line.contains(".begin(") || line.contains(".begin_with(") {
                found.push(format!("{}:{}: {}", file.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(files.len() > 5, "the db folder has its files: {files:?}");
    assert!(found.is_empty(), "a function of db/ opens or commits a transaction:\n{}", found.join("\n"));
}

/// A write transaction is opened by a use case (`app/`) or by the worker
/// (`jobs/`, which completes its job with the job's results), never by the
/// pages, the API or the commands: they call a use case, which decides what
/// commits together.
#[test]
fn only_the_use_cases_and_the_worker_open_write_transactions() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let owners = [src.join("app"), src.join("jobs"), src.join("db")];
    let mut found = Vec::new();
    for file in files.iter().filter(|f| !owners.iter().any(|o| f.starts_with(o))) {
        let code = code_of(&std::fs::read_to_string(file).unwrap());
        for (n, line) in code.lines().enumerate() {
            if line.contains("write_tx(") || line.contains(".begin(") || line.contains(".commit()") {
                found.push(format!("{}:{}: {}", file.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(files.len() > 30, "read {} files", files.len());
    assert!(found.is_empty(), "a transaction opened outside app/ and jobs/:\n{}", found.join("\n"));
}
