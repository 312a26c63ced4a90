//! Architecture checks on the source tree itself (no build of it needed):
//!
//! - the top-level modules (the `pub mod` lines of `src/lib.rs`) depend on each other without
//!   cycles: a reference is `crate::<module>` anywhere in code (use lines, inline paths, `use
//!   crate::{a::x, b::y}` groups), comments and string literals left out; `super::` paths and
//!   references of a module to itself do not count;
//! - no source file under `src/` is over 500 lines, test files (`tests.rs`, or anything under a
//!   `tests/` folder inside `src/`) excepted.
//!
//! Files outside the library's modules (`src/main.rs`, `src/lib.rs`, the binary's `src/cli/`) are
//! scanned for nothing: the binary sits on top of the library and cannot take part in its cycles.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const MAX_LINES: usize = 500;
/// Cycles printed per strongly connected component before the rest are only counted.
const MAX_CYCLES_SHOWN: usize = 100;

// ---- The scan -----------------------------------------------------------------------------------

/// A blanked-out character: a space, or the newline it was, so lines keep their numbers.
fn blank(out: &mut Vec<char>, ch: char) {
    out.push(if ch == '\n' { '\n' } else { ' ' });
}

/// `src` with comments, string literals and char literals replaced by spaces, newlines kept, so
/// that character positions and line numbers still match the original.
fn strip_comments_and_strings(src: &str) -> String {
    let c: Vec<char> = src.chars().collect();
    let mut out: Vec<char> = Vec::with_capacity(c.len());
    let is_ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    let mut i = 0;
    while i < c.len() {
        let at = |k: usize| c.get(k).copied().unwrap_or('\0');
        // Line comment (doc comments included).
        if at(i) == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                blank(&mut out, c[i]);
                i += 1;
            }
            continue;
        }
        // Block comment, nested.
        if at(i) == '/' && at(i + 1) == '*' {
            let mut depth = 0;
            while i < c.len() {
                if at(i) == '/' && at(i + 1) == '*' {
                    depth += 1;
                    blank(&mut out, c[i]);
                    blank(&mut out, c[i + 1]);
                    i += 2;
                } else if at(i) == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    blank(&mut out, c[i]);
                    blank(&mut out, c[i + 1]);
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    blank(&mut out, c[i]);
                    i += 1;
                }
            }
            continue;
        }
        let starts_token = i == 0 || !is_ident(c[i - 1]);
        // Literal prefixes: b"", c"", r"", br"", cr"", r#""#, and b'x'.
        if starts_token && matches!(at(i), 'b' | 'c' | 'r') {
            let mut j = i;
            if matches!(at(j), 'b' | 'c') {
                j += 1;
            }
            let raw = at(j) == 'r';
            if raw {
                j += 1;
            }
            let mut hashes = 0;
            while raw && at(j + hashes) == '#' {
                hashes += 1;
            }
            let quote = at(j + hashes);
            if quote == '"' && (raw || j > i) {
                // Blank the prefix, then the literal.
                for &ch in &c[i..j + hashes] {
                    blank(&mut out, ch);
                }
                i = j + hashes;
                i = if raw {
                    skip_raw_string(&c, i, hashes, &mut out)
                } else {
                    skip_string(&c, i, &mut out)
                };
                continue;
            }
            if quote == '\'' && !raw && at(i) == 'b' && j == i + 1 {
                blank(&mut out, c[i]);
                i = skip_char_or_lifetime(&c, i + 1, &mut out);
                continue;
            }
        }
        if at(i) == '"' {
            i = skip_string(&c, i, &mut out);
            continue;
        }
        if at(i) == '\'' {
            i = skip_char_or_lifetime(&c, i, &mut out);
            continue;
        }
        out.push(c[i]);
        i += 1;
    }
    out.into_iter().collect()
}

/// A `"..."` literal from its opening quote at `i`; returns the index after it.
fn skip_string(c: &[char], mut i: usize, out: &mut Vec<char>) -> usize {
    blank(out, c[i]);
    i += 1;
    while i < c.len() {
        let ch = c[i];
        blank(out, ch);
        i += 1;
        if ch == '\\' && i < c.len() {
            blank(out, c[i]);
            i += 1;
        } else if ch == '"' {
            break;
        }
    }
    i
}

/// A raw string from its opening quote at `i`, closed by `"` and `hashes` times `#`.
fn skip_raw_string(c: &[char], mut i: usize, hashes: usize, out: &mut Vec<char>) -> usize {
    blank(out, c[i]);
    i += 1;
    while i < c.len() {
        if c[i] == '"' && (1..=hashes).all(|k| c.get(i + k) == Some(&'#')) {
            for _ in 0..=hashes {
                blank(out, c[i]);
                i += 1;
            }
            break;
        }
        blank(out, c[i]);
        i += 1;
    }
    i
}

/// A char literal (`'x'`, `'\n'`, `'\u{1F600}'`) is blanked; a lifetime or label (`'a`) is kept.
fn skip_char_or_lifetime(c: &[char], i: usize, out: &mut Vec<char>) -> usize {
    let end = if c.get(i + 1) == Some(&'\\') {
        // Escaped: up to the closing quote.
        (i + 3..c.len()).find(|&k| c[k] == '\'')
    } else if c.get(i + 2) == Some(&'\'') {
        Some(i + 2)
    } else {
        None
    };
    match end {
        Some(end) => {
            for &ch in &c[i..=end] {
                blank(out, ch);
            }
            end + 1
        }
        None => {
            out.push(c[i]);
            i + 1
        }
    }
}

/// The modules of the `pub mod <name>;` lines of `lib.rs`.
fn lib_modules(lib_rs: &str) -> Vec<String> {
    strip_comments_and_strings(lib_rs)
        .lines()
        .filter_map(|line| {
            let rest = line.trim().strip_prefix("pub mod ")?;
            let name = rest.trim().strip_suffix(';')?.trim();
            (!name.is_empty() && name.chars().all(|c| c.is_alphanumeric() || c == '_'))
                .then(|| name.to_owned())
        })
        .collect()
}

/// Every `crate::<name>` (and each `<name>` of a `crate::{...}` group) in the code of `src`, with
/// its 1-based line, for names in `modules`.
fn crate_references(src: &str, modules: &BTreeSet<String>) -> Vec<(String, usize)> {
    let code: Vec<char> = strip_comments_and_strings(src).chars().collect();
    let is_ident = |ch: char| ch.is_alphanumeric() || ch == '_';
    let line_of = |pos: usize| 1 + code[..pos].iter().filter(|&&ch| ch == '\n').count();
    let skip_ws = |mut k: usize| {
        while k < code.len() && code[k].is_whitespace() {
            k += 1;
        }
        k
    };
    let ident_at = |k: usize| -> (String, usize) {
        let end = (k..code.len())
            .find(|&e| !is_ident(code[e]))
            .unwrap_or(code.len());
        (code[k..end].iter().collect(), end)
    };
    let double_colon = |k: usize| code.get(k) == Some(&':') && code.get(k + 1) == Some(&':');
    let mut found = Vec::new();
    let mut push = |name: String, pos: usize| {
        if modules.contains(&name) {
            found.push((name, line_of(pos)));
        }
    };
    let mut i = 0;
    while i < code.len() {
        let (word, end) = ident_at(i);
        if word.is_empty() {
            i += 1;
            continue;
        }
        let whole_word = i == 0 || !is_ident(code[i - 1]);
        if !(whole_word && word == "crate") {
            i = end;
            continue;
        }
        let k = skip_ws(end);
        if !double_colon(k) {
            i = end;
            continue;
        }
        let k = skip_ws(k + 2);
        if code.get(k) == Some(&'{') {
            // A group: the first name of each element at depth 1.
            let mut depth = 1;
            let mut element_start = true;
            let mut j = k + 1;
            while j < code.len() && depth > 0 {
                let ch = code[j];
                if ch == '{' {
                    depth += 1;
                } else if ch == '}' {
                    depth -= 1;
                } else if ch == ',' && depth == 1 {
                    element_start = true;
                } else if element_start && is_ident(ch) {
                    let (name, e) = ident_at(j);
                    push(name, j);
                    element_start = false;
                    j = e;
                    continue;
                } else if !ch.is_whitespace() {
                    element_start = false;
                }
                j += 1;
            }
            i = j;
        } else {
            let (name, e) = ident_at(k);
            if !name.is_empty() {
                push(name, k);
            }
            i = e.max(end);
        }
    }
    found
}

/// Line ranges (1-based, inclusive) of the items marked `#[cfg(test)]` in `src`: a `mod tests { .. }`
/// block, a test-only `use` or helper.
fn test_code_lines(src: &str) -> Vec<(usize, usize)> {
    const MARK: &str = "#[cfg(test)]";
    let code = strip_comments_and_strings(src);
    let line_of = |pos: usize| 1 + code[..pos].matches('\n').count();
    let mut ranges = Vec::new();
    let mut from = 0;
    while let Some(found) = code[from..].find(MARK) {
        let start = from + found;
        let mut depth = 0usize;
        let mut end = code.len();
        for (k, ch) in code[start + MARK.len()..].char_indices() {
            let at = start + MARK.len() + k;
            match ch {
                '{' => depth += 1,
                '}' => {
                    depth = depth.saturating_sub(1);
                    if depth == 0 {
                        end = at;
                        break;
                    }
                }
                ';' if depth == 0 => {
                    end = at;
                    break;
                }
                _ => {}
            }
        }
        ranges.push((
            line_of(start),
            line_of(end.min(code.len().saturating_sub(1))),
        ));
        from = end.max(start + MARK.len()).min(code.len());
    }
    ranges
}

/// The top-level module a file under `src/` belongs to, if it is one of `modules`.
fn module_of(rel: &Path, modules: &BTreeSet<String>) -> Option<String> {
    let first = rel.components().next()?.as_os_str().to_str()?;
    let name = first.strip_suffix(".rs").unwrap_or(first);
    modules.contains(name).then(|| name.to_owned())
}

/// A test file: named `tests.rs`, or under a `tests/` folder inside `src/`.
fn is_test_file(rel: &Path) -> bool {
    rel.file_name().is_some_and(|n| n == "tests.rs")
        || rel
            .parent()
            .is_some_and(|p| p.components().any(|c| c.as_os_str() == "tests"))
}

/// `.rs` files under `dir`, as paths relative to it, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for entry in entries {
            let path = entry.expect("a directory entry under src/").path();
            if path.is_dir() {
                walk(root, &path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(
                    path.strip_prefix(root)
                        .expect("a path under src/")
                        .to_owned(),
                );
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

fn src_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

// ---- The graph ----------------------------------------------------------------------------------

/// One reference of a module to another: where it is, and whether it is test code (a test file
/// or an item under `#[cfg(test)]`).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Site {
    test: bool,
    file: PathBuf,
    line: usize,
}

impl std::fmt::Display for Site {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "src/{}:{}", self.file.display(), self.line)?;
        if self.test {
            write!(f, " (test code)")?;
        }
        Ok(())
    }
}

/// Every edge (from, to) with all the references that make it, production code first.
type Edges = BTreeMap<(String, String), Vec<Site>>;

/// The dependency edges between the library's top-level modules, self-references left out.
fn module_edges(src: &Path, modules: &BTreeSet<String>) -> Edges {
    let mut edges = Edges::new();
    for rel in rust_files(src) {
        let Some(from) = module_of(&rel, modules) else {
            continue;
        };
        let text = read(&src.join(&rel));
        let whole_file_is_test = is_test_file(&rel);
        let tests = test_code_lines(&text);
        for (to, line) in crate_references(&text, modules) {
            if to != from {
                let test =
                    whole_file_is_test || tests.iter().any(|&(a, b)| (a..=b).contains(&line));
                edges.entry((from.clone(), to)).or_default().push(Site {
                    test,
                    file: rel.clone(),
                    line,
                });
            }
        }
    }
    for sites in edges.values_mut() {
        sites.sort();
    }
    edges
}

/// Strongly connected components (Tarjan), each sorted, in a stable order.
fn strongly_connected(nodes: &[String], edges: &Edges) -> Vec<Vec<String>> {
    struct Tarjan<'a> {
        succ: BTreeMap<&'a str, Vec<&'a str>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on_stack: BTreeSet<&'a str>,
        out: Vec<Vec<String>>,
    }
    impl<'a> Tarjan<'a> {
        fn visit(&mut self, v: &'a str) {
            let n = self.index.len();
            self.index.insert(v, n);
            self.low.insert(v, n);
            self.stack.push(v);
            self.on_stack.insert(v);
            for w in self.succ.get(v).cloned().unwrap_or_default() {
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let low = self.low[v].min(self.low[w]);
                    self.low.insert(v, low);
                } else if self.on_stack.contains(w) {
                    let low = self.low[v].min(self.index[w]);
                    self.low.insert(v, low);
                }
            }
            if self.low[v] == self.index[v] {
                let mut component = Vec::new();
                loop {
                    let w = self.stack.pop().expect("v is on the stack");
                    self.on_stack.remove(w);
                    component.push(w.to_owned());
                    if w == v {
                        break;
                    }
                }
                component.sort();
                self.out.push(component);
            }
        }
    }
    let mut t = Tarjan {
        succ: BTreeMap::new(),
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        out: Vec::new(),
    };
    for (from, to) in edges.keys() {
        t.succ.entry(from).or_default().push(to);
    }
    for v in nodes {
        if !t.index.contains_key(v.as_str()) {
            t.visit(v);
        }
    }
    t.out.sort();
    t.out
}

/// Elementary cycles inside `component`, each starting at its smallest module, in a stable order;
/// at most `limit` (the second value is whether there were more).
fn cycles_in(component: &[String], edges: &Edges, limit: usize) -> (Vec<Vec<String>>, bool) {
    fn extend(
        start: &str,
        path: &mut Vec<String>,
        allowed: &BTreeSet<&str>,
        edges: &Edges,
        out: &mut Vec<Vec<String>>,
        limit: usize,
    ) -> bool {
        let last = path.last().expect("a path starts at its module").clone();
        let next: Vec<&String> = edges
            .keys()
            .filter(|(from, _)| *from == last)
            .map(|(_, to)| to)
            .collect();
        for to in next {
            if to == start {
                if out.len() == limit {
                    return false;
                }
                out.push(path.clone());
            } else if allowed.contains(to.as_str()) && !path.contains(to) {
                path.push(to.clone());
                let go_on = extend(start, path, allowed, edges, out, limit);
                path.pop();
                if !go_on {
                    return false;
                }
            }
        }
        true
    }
    let mut out = Vec::new();
    for (k, start) in component.iter().enumerate() {
        // Cycles through `start` and modules after it only: each cycle found once.
        let allowed: BTreeSet<&str> = component[k + 1..].iter().map(String::as_str).collect();
        let mut path = vec![start.clone()];
        if !extend(start, &mut path, &allowed, edges, &mut out, limit) {
            return (out, true);
        }
    }
    (out, false)
}

fn plural(n: usize, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

/// The report of every component with more than one module, empty when there is none.
fn cycle_report(modules: &[String], edges: &Edges) -> String {
    let mut report = String::new();
    let tangled: Vec<Vec<String>> = strongly_connected(modules, edges)
        .into_iter()
        .filter(|c| c.len() > 1)
        .collect();
    for (n, component) in tangled.iter().enumerate() {
        let (mut cycles, more) = cycles_in(component, edges, MAX_CYCLES_SHOWN);
        cycles.sort_by(|a, b| a.len().cmp(&b.len()).then_with(|| a.cmp(b)));
        let inner: Vec<_> = edges
            .iter()
            .filter(|((f, t), _)| component.contains(f) && component.contains(t))
            .collect();
        let _ = writeln!(
            report,
            "\ncomponent {} of {}: {} modules depend on each other in a circle: {}",
            n + 1,
            tangled.len(),
            component.len(),
            component.join(", ")
        );
        let _ = writeln!(
            report,
            "  {} edges inside it (each with one reference, production code first, and how many there are):",
            inner.len()
        );
        let width = inner
            .iter()
            .map(|((f, t), _)| f.len() + t.len())
            .max()
            .unwrap_or(0);
        for ((from, to), sites) in &inner {
            let files: BTreeSet<_> = sites.iter().map(|s| &s.file).collect();
            let in_tests = sites.iter().filter(|s| s.test).count();
            let tests = match in_tests {
                0 => String::new(),
                n if n == sites.len() => ", all in test code".to_owned(),
                n => format!(", {n} in test code"),
            };
            let _ = writeln!(
                report,
                "    {from} -> {to}{:pad$}  {}  ({} in {}{tests})",
                "",
                sites[0],
                plural(sites.len(), "reference"),
                plural(files.len(), "file"),
                pad = width - from.len() - to.len(),
            );
        }
        let _ = writeln!(
            report,
            "  {}{}, shortest first, each edge with one reference that makes it:",
            if more { "the first " } else { "" },
            plural(cycles.len(), "cycle")
        );
        for cycle in &cycles {
            let mut chain = cycle.clone();
            chain.push(cycle[0].clone());
            let _ = writeln!(report, "    {}", chain.join(" -> "));
            for pair in chain.windows(2) {
                let site = &edges[&(pair[0].clone(), pair[1].clone())][0];
                let _ = writeln!(report, "        {} -> {}: {site}", pair[0], pair[1]);
            }
        }
        if more {
            let _ = writeln!(report, "    ... and more (only {MAX_CYCLES_SHOWN} shown)");
        }
    }
    report
}

// ---- The checks ---------------------------------------------------------------------------------

#[test]
fn no_cycles_between_top_level_modules() {
    let src = src_dir();
    let modules = lib_modules(&read(&src.join("lib.rs")));
    assert!(
        modules.len() > 1,
        "found {modules:?} in src/lib.rs: the `pub mod` parsing is broken"
    );
    let set: BTreeSet<String> = modules.iter().cloned().collect();
    let edges = module_edges(&src, &set);
    assert!(
        !edges.is_empty(),
        "no reference between top-level modules found at all: the scan is broken"
    );
    let report = cycle_report(&modules, &edges);
    assert!(
        report.is_empty(),
        "the top-level modules of src/lib.rs ({}) must form a graph without cycles; \
         a strongly connected component with more than one module was found:\n{report}",
        modules.join(", ")
    );
}

#[test]
fn no_source_file_over_500_lines() {
    let src = src_dir();
    let files = rust_files(&src);
    assert!(files.len() > 10, "found only {files:?} under src/");
    let mut long: Vec<(usize, PathBuf)> = files
        .into_iter()
        .filter(|rel| !is_test_file(rel))
        .map(|rel| (read(&src.join(&rel)).lines().count(), rel))
        .filter(|(n, _)| *n > MAX_LINES)
        .collect();
    long.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
    let list: String = long
        .iter()
        .map(|(n, rel)| format!("\n    {n:>5} lines  src/{}", rel.display()))
        .collect();
    assert!(
        long.is_empty(),
        "{} source files under src/ are over {MAX_LINES} lines (test files, `tests.rs` or under \
         a `tests/` folder, excepted); split them by concern:{list}",
        long.len()
    );
}

// ---- The scan's own tests -----------------------------------------------------------------------

fn names(refs: &[(String, usize)]) -> Vec<(&str, usize)> {
    refs.iter().map(|(n, l)| (n.as_str(), *l)).collect()
}

fn set(names: &[&str]) -> BTreeSet<String> {
    names.iter().map(|s| s.to_string()).collect()
}

#[test]
fn scan_finds_use_lines_groups_and_inline_paths() {
    let modules = set(&["a", "b", "c", "d", "e", "f", "g", "h", "k"]);
    let src = r#"use crate::a::x;
use crate::{b::y, c::{z, w}, self};
pub use crate::{
    d::{self, D},
    e,
};
fn f() -> crate::f::T { crate :: g :: run(); let x = crate::
    h::X; }
use crate::NOT_A_MODULE;
use crate::{*, k::*};
"#;
    assert_eq!(
        names(&crate_references(src, &modules)),
        vec![
            ("a", 1),
            ("b", 2),
            ("c", 2),
            ("d", 4),
            ("e", 5),
            ("f", 7),
            ("g", 7),
            ("h", 8),
            ("k", 10)
        ]
    );
}

#[test]
fn scan_ignores_comments_strings_and_lookalikes() {
    let modules = set(&["a", "b", "c", "d", "e", "f", "g", "h", "i", "j", "k"]);
    let src = r##"// use crate::a;
/// [`crate::b::B`] in a doc comment
/* crate::c /* nested crate::d */ still a comment crate::e */
let s = "crate::f \" crate::g";
let r = r#"crate::h "quoted" crate::h"#;
let bytes = b"crate::i"; let t = br"crate::i";
pub(crate) fn visible() {} let notcrate::j = 0; let mycrate::j = 0;
let q = '"'; let l: &'static str = crate::k::K; let e = '\''; let n = b'"';
"##;
    assert_eq!(names(&crate_references(src, &modules)), vec![("k", 8)]);
}

#[test]
fn scan_keeps_code_after_literals_and_lifetimes() {
    let modules = set(&["a", "b", "c", "d"]);
    let src = "fn f<'a>(x: &'a str) -> crate::a::A { 'outer: loop { break 'outer; } }\n\
               let s = \"}\"; crate::b::run(); let u = '\\u{1F600}'; crate::c::go();\n\
               let raw_ident = r#type; crate::d::x();\n";
    assert_eq!(
        names(&crate_references(src, &modules)),
        vec![("a", 1), ("b", 2), ("c", 2), ("d", 3)]
    );
}

#[test]
fn stripping_keeps_lines_and_offsets() {
    let src = "a /* x\ny */ b \"s\ns\" c // d\ne";
    let stripped = strip_comments_and_strings(src);
    assert_eq!(stripped.chars().count(), src.chars().count());
    assert_eq!(stripped.lines().count(), src.lines().count());
    let words: Vec<&str> = stripped.split_whitespace().collect();
    assert_eq!(words, ["a", "b", "c", "e"]);
}

#[test]
fn test_code_is_the_items_under_cfg_test() {
    let src = "use crate::a;\n#[cfg(test)]\nuse crate::b;\nfn f() {}\n#[cfg(test)]\nmod tests {\n    \
               fn g() { let s = \"}\"; }\n}\nfn h() {}\n";
    assert_eq!(test_code_lines(src), vec![(2, 3), (5, 8)]);
}

#[test]
fn lib_modules_are_the_pub_mod_lines() {
    let lib = "//! doc\n// pub mod commented;\npub mod bench;\npub mod control;\nmod private;\n\
               pub use control::X;\n";
    assert_eq!(lib_modules(lib), ["bench", "control"]);
}

#[test]
fn files_map_to_modules_and_tests_are_recognised() {
    let modules = set(&["hw", "profile"]);
    assert_eq!(
        module_of(Path::new("hw/rig/tests.rs"), &modules).as_deref(),
        Some("hw")
    );
    assert_eq!(
        module_of(Path::new("hw/mod.rs"), &modules).as_deref(),
        Some("hw")
    );
    assert_eq!(
        module_of(Path::new("profile.rs"), &modules).as_deref(),
        Some("profile")
    );
    assert_eq!(module_of(Path::new("main.rs"), &modules), None);
    assert_eq!(module_of(Path::new("cli/review.rs"), &modules), None);
    assert!(is_test_file(Path::new("hw/sciencemode/tests.rs")));
    assert!(is_test_file(Path::new("ui/tests/screens.rs")));
    assert!(!is_test_file(Path::new("session/review/read.rs")));
    assert!(!is_test_file(Path::new("hw/tests_support.rs")));
}

#[test]
fn cycles_are_found_and_reported_with_their_edges() {
    let modules: Vec<String> = ["a", "b", "c", "d"].map(String::from).into();
    let mut edges = Edges::new();
    for (from, to, line) in [("a", "b", 1), ("b", "a", 2), ("b", "c", 3), ("c", "a", 4)] {
        edges.insert(
            (from.into(), to.into()),
            vec![Site {
                test: false,
                file: PathBuf::from(format!("{from}.rs")),
                line,
            }],
        );
    }
    let test = Site {
        test: true,
        file: PathBuf::from("c/tests.rs"),
        line: 9,
    };
    edges.insert(("c".into(), "d".into()), vec![test]);
    assert_eq!(
        strongly_connected(&modules, &edges),
        vec![vec!["a", "b", "c"], vec!["d"]]
    );
    let report = cycle_report(&modules, &edges);
    assert!(report.contains("a -> b -> a\n"), "{report}");
    assert!(report.contains("a -> b -> c -> a\n"), "{report}");
    assert!(report.contains("c -> a: src/c.rs:4\n"), "{report}");
    assert!(
        report.contains("1 cycle") || report.contains("2 cycles"),
        "{report}"
    );
    assert!(!report.contains("-> d"), "d is not in a cycle: {report}");
    edges.remove(&("b".into(), "a".into()));
    edges.remove(&("c".into(), "a".into()));
    assert_eq!(cycle_report(&modules, &edges), "");
}

/// The foundations stay foundations: the vocabulary imports nothing of the crate, the simulator
/// only the vocabulary and file input (no profile, no safety gate), and the profile only those.
#[test]
fn the_vocabulary_the_model_and_the_profile_sit_at_the_bottom() {
    let src = src_dir();
    let modules: BTreeSet<String> = lib_modules(&read(&src.join("lib.rs")))
        .into_iter()
        .collect();
    let edges = module_edges(&src, &modules);
    for (module, allowed) in [
        ("units", &[][..]),
        ("input", &[][..]),
        ("model", &["units", "input"][..]),
        ("profile", &["units", "input"][..]),
        ("safety", &["units", "profile"][..]),
    ] {
        let outside: Vec<String> = edges
            .iter()
            .filter(|((from, to), _)| from == module && !allowed.contains(&to.as_str()))
            .map(|((_, to), sites)| format!("{module} -> {to} at {}", sites[0]))
            .collect();
        assert!(
            outside.is_empty(),
            "{module} may import only {allowed:?}:\n{}",
            outside.join("\n")
        );
    }
}
