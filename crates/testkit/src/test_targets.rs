//! A guard on the workspace's test layout. Most crates build their integration tests as one
//! binary (`autotests = false` and a `[[test]]` target `tests/all.rs` that takes the other
//! files in as modules with `#[path]`). Cargo then no longer picks up a new file in `tests/`
//! by itself: a file that neither a `[[test]]` target nor a module of one names would not be
//! compiled at all, and its tests would silently never run. The test here fails in that case,
//! and also when a file is built twice (as a target of its own and as a module of another).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// What [`check`] found wrong in a workspace's test layout, one line per problem.
fn check(root: &Path) -> Vec<String> {
    let mut problems = Vec::new();
    let ws: toml::Table = read_toml(&root.join("Cargo.toml"));
    let members = ws
        .get("workspace")
        .and_then(|w| w.get("members"))
        .and_then(|m| m.as_array())
        .unwrap_or_else(|| panic!("{}: no [workspace] members", root.display()));
    for m in members {
        let dir = root.join(m.as_str().expect("a member is a path"));
        problems.extend(check_crate(&dir));
    }
    problems
}

/// The problems of one crate (its directory `dir`).
fn check_crate(dir: &Path) -> Vec<String> {
    let manifest = dir.join("Cargo.toml");
    let t = read_toml(&manifest);
    let autotests = t
        .get("package")
        .and_then(|p| p.get("autotests"))
        .and_then(|a| a.as_bool())
        .unwrap_or(true);
    let tests = dir.join("tests");
    // The files cargo would take as test targets by itself: tests/*.rs and tests/*/main.rs.
    let mut files = BTreeSet::new();
    if let Ok(entries) = std::fs::read_dir(&tests) {
        for e in entries {
            let p = e.expect("reading tests/").path();
            if p.is_file() && p.extension().is_some_and(|x| x == "rs") {
                files.insert(p);
            } else if p.join("main.rs").is_file() {
                files.insert(p.join("main.rs"));
            }
        }
    }
    // The declared targets.
    let mut targets = BTreeSet::new();
    for target in t
        .get("test")
        .and_then(|a| a.as_array())
        .into_iter()
        .flatten()
    {
        let path = match target.get("path").and_then(|p| p.as_str()) {
            Some(p) => dir.join(p),
            None => {
                let name = target
                    .get("name")
                    .and_then(|n| n.as_str())
                    .unwrap_or_else(|| panic!("{}: a [[test]] without a name", manifest.display()));
                tests.join(format!("{name}.rs"))
            }
        };
        targets.insert(path);
    }
    if autotests {
        targets.extend(files.iter().cloned());
    }
    // The files the targets take in with `#[path]`, and the ones those take in, and so on.
    let mut included = BTreeSet::new();
    let mut todo: Vec<PathBuf> = targets.iter().cloned().collect();
    while let Some(f) = todo.pop() {
        for inc in path_modules(&f) {
            if included.insert(inc.clone()) {
                todo.push(inc);
            }
        }
    }
    let mut problems = Vec::new();
    for f in &files {
        let name = f.strip_prefix(dir).unwrap_or(f).display();
        let (target, module) = (targets.contains(f), included.contains(f));
        if !target && !module {
            problems.push(format!(
                "{}: {name} is in no test target: add it to tests/all.rs \
                 (`#[path = \"...\"] mod ...;`) or as a [[test]] in Cargo.toml",
                dir.display()
            ));
        } else if target && module {
            problems.push(format!(
                "{}: {name} is a test target of its own and a module of another one: \
                 its tests would run twice",
                dir.display()
            ));
        }
    }
    for f in targets.iter().chain(&included) {
        if !f.is_file() {
            problems.push(format!("{}: {} does not exist", dir.display(), f.display()));
        }
    }
    problems
}

/// The files named by the `#[path = "..."]` attributes of `file` (relative to its folder).
fn path_modules(file: &Path) -> Vec<PathBuf> {
    let Ok(src) = std::fs::read_to_string(file) else {
        return Vec::new(); // reported as missing by the caller
    };
    let base = file.parent().expect("a file has a folder");
    src.lines()
        .filter_map(|l| {
            let rest = l
                .trim()
                .strip_prefix("#[path")?
                .trim_start()
                .strip_prefix('=')?;
            let rest = rest.trim_start().strip_prefix('"')?;
            let end = rest.find('"')?;
            Some(base.join(&rest[..end]))
        })
        .collect()
}

fn read_toml(path: &Path) -> toml::Table {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("{}: not valid TOML: {e}", path.display()))
}

#[test]
fn every_test_file_is_built() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let problems = check(&root);
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_guard_sees_a_file_no_target_builds() {
    // A small workspace: crate `a` lists its tests, crate `b` leaves them to cargo.
    let ws = tempfile::tempdir().expect("a temporary folder");
    let w = ws.path();
    let write = |p: &str, s: &str| {
        let p = w.join(p);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, s).unwrap();
    };
    write("Cargo.toml", "[workspace]\nmembers = [\"a\", \"b\"]\n");
    write(
        "a/Cargo.toml",
        "[package]\nname = \"a\"\nautotests = false\n\n[[test]]\nname = \"all\"\n\
         path = \"tests/all.rs\"\n\n[[test]]\nname = \"own\"\n",
    );
    write("a/tests/all.rs", "#[path = \"one.rs\"]\nmod one;\n");
    write("a/tests/one.rs", "mod common;\n");
    write("a/tests/common/mod.rs", "");
    write("a/tests/own.rs", "");
    write("b/Cargo.toml", "[package]\nname = \"b\"\n");
    write("b/tests/free.rs", "");
    write("b/tests/dir/main.rs", "");
    assert_eq!(check(w), Vec::<String>::new());

    // A new file nobody names, a directory target with autotests off, and one built twice.
    write("a/tests/forgotten.rs", "");
    write("a/tests/dir/main.rs", "");
    write(
        "a/tests/all.rs",
        "#[path = \"one.rs\"]\nmod one;\n#[path = \"own.rs\"]\nmod own;\n",
    );
    let problems = check(w);
    assert_eq!(problems.len(), 3, "{problems:#?}");
    assert!(
        problems[0].contains("tests/dir/main.rs is in no test target"),
        "{problems:#?}"
    );
    assert!(
        problems[1].contains("tests/forgotten.rs is in no test target"),
        "{problems:#?}"
    );
    assert!(problems[2].contains("tests/own.rs is a test target of its own and a module"));

    // A target whose file is gone.
    std::fs::remove_file(w.join("a/tests/one.rs")).unwrap();
    let problems = check(w);
    assert!(
        problems.iter().any(|p| p.contains("one.rs does not exist")),
        "{problems:#?}"
    );
}
