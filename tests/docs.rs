//! The docs are tested: every `flyloop` command line of README.md and of the guide
//! (`docs/guide/*.md`) parses against the real `flyloop` argument parser, every file the docs
//! name exists, every link leads somewhere, and every guide page is reachable from the README.
//!
//! What is read, exactly (the guide's index, "Commands in these pages", says the same to
//! writers):
//!
//! - Command lines come from fenced code blocks marked `sh`, `bash`, `shell`, `console` or
//!   `text`, or not marked, and from inline code (backtick spans outside code blocks). A block
//!   line is read as the shell reads it: lines joined at a trailing `\`, quotes removed, split
//!   into simple commands at `;`, `&&`, `||`, `|` and `&`, a leading `do`, `then`, ... or
//!   `NAME=value` dropped, redirections (`> file`) and `#` comments removed. A command whose
//!   program is `flyloop` (or a path ending in `/flyloop`) is run with `FLYLOOP_PARSE_ONLY` set:
//!   `flyloop` parses its arguments with clap and exits 0 without doing anything, or prints
//!   clap's error and exits 2. Nothing flies.
//! - Inline code may be a fragment (`flyloop plot --heatmap Ts,Td`, `flyloop analyze closed-loop
//!   --sweep-ts`): clap's "required arguments were not provided", a missing subcommand and a
//!   flag named without its value are allowed there, nothing else.
//! - A synopsis (a command with an unquoted word starting with `[`, as in `flyloop run
//!   [SCENARIO.toml] [--out DIR]`) is checked by its subcommand's `--help`: the subcommand must
//!   exist and list every `--flag` the synopsis names. The peer programs (`flyloop-sensors`,
//!   `flyloop-sim`, `flyloop-circuit`) have no parse-only mode and are always checked so.
//! - A command meant to fail ends in a comment `# fails: why`: it must still parse (the refusal
//!   comes when it runs) and the files it names need not exist. `# fails: parse` means the
//!   parser itself must refuse it (exit 2).
//! - Paths: in code (blocks and inline), every word part made of `A-Za-z0-9_.-/` with a `/` in it
//!   whose first folder is one of the repository's top-level entries (`circuits/`, `docs/`,
//!   `scenarios/`, ...; not `runs/` or `target/`) must exist relative to the repository's root.
//!   The values of `--out`, `--figures`, `--frames` and `--series` and redirection targets are
//!   outputs and are not checked. Link targets (`[text](target)`) must exist relative to their
//!   page, and a `#fragment` must be a heading of the page it names (GitHub's anchors).
//!
//! That it catches what it is for was shown on the real README and guide (and is kept by
//! `the_checker_catches_a_misspelt_flag_a_missing_file_and_a_dead_link` below):
//!
//! - `--swap-circuit` misspelt `--swap-circut` in the README's tour, the test fails with
//!   `README.md:99: flyloop run --set circuit.file=pid-pitch --swap-at-wingbeat 50 --swap-circut
//!   pid-pitch --inherit-state --out runs/swap: flyloop refuses it: error: unexpected argument
//!   '--swap-circut' found`;
//! - `scenarios/pitch-recovery.toml` removed, it fails with
//!   `docs/guide/stability.md:101: scenarios/pitch-recovery.toml does not exist`,
//!   `docs/guide/stability.md:83: ...` and `docs/guide/sweeps.md:21: ...` (every place that
//!   names it).

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::path::{Component, Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// The environment variable that makes `flyloop` parse its arguments and exit.
const PARSE_ONLY: &str = "FLYLOOP_PARSE_ONLY";

/// Flags whose value is a file or folder a command writes, not one the docs name.
const OUTPUT_FLAGS: [&str; 4] = ["--out", "--figures", "--frames", "--series"];

/// The workspace's programs other than `flyloop`.
const PEERS: [&str; 3] = ["flyloop-sim", "flyloop-sensors", "flyloop-circuit"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// README.md and every page of the guide, as paths relative to the root.
fn pages() -> Vec<String> {
    let mut v = vec!["README.md".to_string()];
    let mut guide: Vec<String> = std::fs::read_dir(root().join("docs/guide"))
        .expect("docs/guide exists")
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".md"))
        .map(|n| format!("docs/guide/{n}"))
        .collect();
    guide.sort();
    v.extend(guide);
    v
}

// ------------------------------------------------------------------------------ Markdown

/// What a page says in code and links.
#[derive(Debug, Default)]
struct Page {
    /// Logical lines of shell-like code blocks (continuations joined), with their first line.
    shell: Vec<(usize, String)>,
    /// Lines of other code blocks (TOML, Python, ...): read for paths only.
    other_code: Vec<(usize, String)>,
    /// Inline code spans, with their line.
    inline: Vec<(usize, String)>,
    /// Link and image targets, with their line.
    links: Vec<(usize, String)>,
    /// The anchors of the page's headings, as GitHub makes them.
    anchors: BTreeSet<String>,
}

fn is_shell_info(info: &str) -> bool {
    matches!(info, "" | "sh" | "bash" | "shell" | "console" | "text")
}

/// An opening or closing code fence: its character, length, indentation and info string.
fn fence(line: &str) -> Option<(char, usize, usize, String)> {
    let indent = line.len() - line.trim_start().len();
    let t = line.trim_start();
    let c = t.chars().next()?;
    if c != '`' && c != '~' {
        return None;
    }
    let n = t.chars().take_while(|&x| x == c).count();
    if n < 3 {
        return None;
    }
    let info = t[n..].trim();
    if c == '`' && info.contains('`') {
        return None;
    }
    let info = info.split_whitespace().next().unwrap_or("").to_string();
    Some((c, n, indent, info))
}

fn parse_page(text: &str) -> Page {
    let mut page = Page::default();
    let mut slugs: HashMap<String, usize> = HashMap::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut para: Vec<(usize, &str)> = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        if let Some((c, n, indent, info)) = fence(line) {
            flush_paragraph(&mut para, &mut page);
            let mut body: Vec<(usize, String)> = Vec::new();
            i += 1;
            while i < lines.len() {
                if let Some((c2, n2, _, info2)) = fence(lines[i]) {
                    if c2 == c && n2 >= n && info2.is_empty() {
                        break;
                    }
                }
                let l = lines[i];
                let cut = l.len() - l.trim_start().len();
                body.push((i + 1, l[cut.min(indent)..].to_string()));
                i += 1;
            }
            i += 1; // the closing fence
            if is_shell_info(&info) {
                let mut k = 0;
                while k < body.len() {
                    let (first, mut logical) = body[k].clone();
                    while ends_in_continuation(&logical) && k + 1 < body.len() {
                        logical.pop();
                        k += 1;
                        logical.push(' ');
                        logical.push_str(&body[k].1);
                    }
                    page.shell.push((first, logical));
                    k += 1;
                }
            } else {
                page.other_code.extend(body);
            }
            continue;
        }
        if line.trim().is_empty() {
            flush_paragraph(&mut para, &mut page);
        } else if let Some(h) = heading(line) {
            flush_paragraph(&mut para, &mut page);
            let slug = github_slug(&h);
            let n = slugs.entry(slug.clone()).or_insert(0);
            page.anchors
                .insert(if *n == 0 { slug } else { format!("{slug}-{n}") });
            *n += 1;
            para.push((i + 1, line));
            flush_paragraph(&mut para, &mut page);
        } else {
            para.push((i + 1, line));
        }
        i += 1;
    }
    flush_paragraph(&mut para, &mut page);
    page
}

fn ends_in_continuation(s: &str) -> bool {
    let n = s.chars().rev().take_while(|&c| c == '\\').count();
    n % 2 == 1
}

/// An ATX heading's text.
fn heading(line: &str) -> Option<String> {
    let t = line.trim_start();
    let n = t.chars().take_while(|&c| c == '#').count();
    if (1..=6).contains(&n) && t[n..].starts_with(' ') {
        Some(t[n..].trim().trim_end_matches('#').trim().to_string())
    } else {
        None
    }
}

/// GitHub's anchor of a heading: lower case; letters, digits, `-`, `_` and spaces kept,
/// everything else dropped; spaces become `-`.
fn github_slug(h: &str) -> String {
    h.to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == '-' || *c == '_' || *c == ' ')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// Takes a paragraph's inline code spans and links.
fn flush_paragraph(para: &mut Vec<(usize, &str)>, page: &mut Page) {
    if para.is_empty() {
        return;
    }
    let first = para[0].0;
    let text: String = para.iter().map(|(_, l)| *l).collect::<Vec<_>>().join("\n");
    para.clear();
    let line_at = |pos: usize| first + text[..pos].matches('\n').count();
    let b = text.as_bytes();
    let mut prose = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'`' {
            let n = b[i..].iter().take_while(|&&c| c == b'`').count();
            // The closing run: exactly n backticks.
            let mut j = i + n;
            let mut close = None;
            while j < b.len() {
                if b[j] == b'`' {
                    let m = b[j..].iter().take_while(|&&c| c == b'`').count();
                    if m == n {
                        close = Some(j);
                        break;
                    }
                    j += m;
                } else {
                    j += 1;
                }
            }
            match close {
                Some(j) => {
                    let mut code = text[i + n..j].replace('\n', " ");
                    if code.len() >= 2
                        && code.starts_with(' ')
                        && code.ends_with(' ')
                        && !code.trim().is_empty()
                    {
                        code = code[1..code.len() - 1].to_string();
                    }
                    page.inline.push((line_at(i), code));
                    prose.push_str(&" ".repeat(j + n - i));
                    i = j + n;
                }
                None => {
                    prose.push_str(&text[i..i + n]);
                    i += n;
                }
            }
        } else {
            let ch = text[i..].chars().next().unwrap();
            prose.push(ch);
            i += ch.len_utf8();
        }
    }
    // Links and images: `](target)` or `](target "title")`, outside code spans.
    let mut from = 0;
    while let Some(k) = prose[from..].find("](") {
        let s = from + k + 2;
        let Some(e) = prose[s..].find(')') else { break };
        let inner = prose[s..s + e].trim();
        let target = inner.split_whitespace().next().unwrap_or("");
        let target = target.trim_start_matches('<').trim_end_matches('>');
        page.links.push((line_at(s), target.to_string()));
        from = s + e;
    }
}

// ------------------------------------------------------------------------------ the shell

/// A word of a command line after quote removal, and whether it began with an unquoted `[`.
#[derive(Debug, Clone)]
struct Word {
    text: String,
    bracket: bool,
}

/// One simple command: its words, its redirection targets, its line's comment.
#[derive(Debug, Clone, Default)]
struct Simple {
    words: Vec<Word>,
    redirects: Vec<String>,
    comment: Option<String>,
}

/// The state of [`split_shell`] while it reads a line.
#[derive(Default)]
struct Splitter {
    out: Vec<Simple>,
    cur: Simple,
    word: String,
    in_word: bool,
    word_bracket: bool,
    redirect_next: bool,
}

impl Splitter {
    fn end_word(&mut self) {
        if !self.in_word {
            return;
        }
        let text = std::mem::take(&mut self.word);
        if self.redirect_next {
            self.cur.redirects.push(text);
            self.redirect_next = false;
        } else {
            self.cur.words.push(Word {
                text,
                bracket: self.word_bracket,
            });
        }
        self.in_word = false;
        self.word_bracket = false;
    }

    fn end_command(&mut self) {
        self.end_word();
        let c = std::mem::take(&mut self.cur);
        if !c.words.is_empty() || !c.redirects.is_empty() || c.comment.is_some() {
            self.out.push(c);
        }
    }
}

/// Splits one logical line as the shell would, into simple commands.
fn split_shell(line: &str) -> Vec<Simple> {
    let mut sp = Splitter::default();
    let mut depth = 0usize; // unquoted [ ] depth: inside a synopsis's brackets | is a word
    let chars: Vec<char> = line.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        match c {
            ' ' | '\t' => {
                sp.end_word();
                i += 1;
            }
            '#' if !sp.in_word => {
                sp.cur.comment = Some(chars[i + 1..].iter().collect::<String>().trim().to_string());
                break;
            }
            '\'' => {
                sp.in_word = true;
                i += 1;
                while i < chars.len() && chars[i] != '\'' {
                    sp.word.push(chars[i]);
                    i += 1;
                }
                i += 1;
            }
            '"' => {
                sp.in_word = true;
                i += 1;
                while i < chars.len() && chars[i] != '"' {
                    if chars[i] == '\\'
                        && i + 1 < chars.len()
                        && matches!(chars[i + 1], '"' | '\\' | '$' | '`')
                    {
                        i += 1;
                    }
                    sp.word.push(chars[i]);
                    i += 1;
                }
                i += 1;
            }
            '\\' => {
                sp.in_word = true;
                if i + 1 < chars.len() {
                    sp.word.push(chars[i + 1]);
                }
                i += 2;
            }
            '|' if depth > 0 => {
                sp.in_word = true;
                sp.word.push(c);
                i += 1;
            }
            ';' | '&' | '|' => {
                sp.end_command();
                i += 1;
                while i < chars.len() && (chars[i] == '&' || chars[i] == '|') {
                    i += 1;
                }
            }
            '>' | '<' => {
                // A file descriptor number before it is part of the redirection.
                if sp.in_word && !sp.word.is_empty() && sp.word.chars().all(|d| d.is_ascii_digit())
                {
                    sp.word.clear();
                    sp.in_word = false;
                } else {
                    sp.end_word();
                }
                i += 1;
                while i < chars.len() && matches!(chars[i], '>' | '&') {
                    i += 1;
                }
                sp.redirect_next = true;
            }
            _ => {
                if !sp.in_word && c == '[' {
                    sp.word_bracket = true;
                }
                if c == '[' {
                    depth += 1;
                } else if c == ']' {
                    depth = depth.saturating_sub(1);
                }
                sp.in_word = true;
                sp.word.push(c);
                i += 1;
            }
        }
    }
    sp.end_command();
    let mut out = sp.out;
    // Keywords and assignments before the program.
    for s in &mut out {
        while let Some(w) = s.words.first() {
            let t = w.text.as_str();
            let assignment = t.split_once('=').is_some_and(|(n, _)| {
                !n.is_empty()
                    && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                    && !n.starts_with(|c: char| c.is_ascii_digit())
            });
            if matches!(
                t,
                "do" | "then" | "else" | "elif" | "if" | "while" | "until" | "!" | "time"
            ) || assignment
            {
                s.words.remove(0);
            } else {
                break;
            }
        }
    }
    out
}

// ------------------------------------------------------------------------------ checks

enum Program {
    Flyloop,
    Peer(&'static str),
}

fn program(w: &str) -> Option<Program> {
    let name = w.rsplit('/').next().unwrap_or(w);
    if name == "flyloop" {
        return Some(Program::Flyloop);
    }
    PEERS.iter().find(|p| **p == name).map(|p| Program::Peer(p))
}

/// The outcome of running a program with the parse-only variable: exit code, stdout, stderr.
type Outcome = (Option<i32>, String, String);

fn run_parse_only(exe: &Path, args: &[String]) -> Outcome {
    type Cache = HashMap<(PathBuf, Vec<String>), Outcome>;
    static CACHE: Mutex<Option<Cache>> = Mutex::new(None);
    let key = (exe.to_path_buf(), args.to_vec());
    if let Some(o) = CACHE
        .lock()
        .unwrap()
        .get_or_insert_with(HashMap::new)
        .get(&key)
    {
        return o.clone();
    }
    let out = Command::new(exe)
        .args(args)
        .env(PARSE_ONLY, "1")
        .current_dir(root())
        .output()
        .unwrap_or_else(|e| panic!("start {}: {e}", exe.display()));
    let o = (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    CACHE
        .lock()
        .unwrap()
        .get_or_insert_with(HashMap::new)
        .insert(key, o.clone());
    o
}

/// The first line of clap's message (its `error:` line, or the first line of a help it printed).
fn first_error_line(stderr: &str) -> String {
    stderr
        .lines()
        .find(|l| l.starts_with("error:"))
        .or_else(|| stderr.lines().find(|l| !l.trim().is_empty()))
        .unwrap_or("")
        .to_string()
}

/// Checks one simple command; `inline` says it came from inline code. Problems go to `errs`.
fn check_command(s: &Simple, inline: bool, at: &str, errs: &mut Vec<String>) {
    let Some(first) = s.words.first() else { return };
    let Some(prog) = program(&first.text) else {
        return;
    };
    let args: Vec<String> = s.words[1..].iter().map(|w| w.text.clone()).collect();
    if args.is_empty() {
        return; // the program's name alone
    }
    let shown = s
        .words
        .iter()
        .map(|w| w.text.as_str())
        .collect::<Vec<_>>()
        .join(" ");
    let fails = s.comment.as_deref().filter(|c| c.starts_with("fails"));
    let fails_parse = fails.is_some_and(|c| {
        c.trim_start_matches("fails")
            .trim_start_matches(':')
            .trim()
            .starts_with("parse")
    });
    let synopsis = s.words[1..].iter().any(|w| w.bracket);
    if std::env::var_os("DOCS_TEST_LIST").is_some() {
        // `DOCS_TEST_LIST=1 cargo test --test docs -- --nocapture` lists what is checked.
        let how = if synopsis || matches!(prog, Program::Peer(_)) {
            "by --help"
        } else if inline {
            "parse (inline)"
        } else {
            "parse"
        };
        eprintln!("{at}: {how}: {shown}");
    }
    let (exe, name) = match &prog {
        Program::Flyloop => (flyloop_tests::bin_dir().join("flyloop"), "flyloop"),
        Program::Peer(p) => (flyloop_tests::bin_dir().join(p), *p),
    };
    if synopsis || matches!(prog, Program::Peer(_)) {
        // The subcommand (and any leading positionals), then `--help`.
        let mut lead: Vec<String> = s.words[1..]
            .iter()
            .take_while(|w| !w.bracket && !w.text.starts_with('-') && w.text != "...")
            .map(|w| w.text.clone())
            .collect();
        lead.push("--help".into());
        let (code, help, stderr) = run_parse_only(&exe, &lead);
        if code != Some(0) {
            errs.push(format!(
                "{at}: {shown}: `{name} {}` fails: {}",
                lead.join(" "),
                first_error_line(&stderr)
            ));
            return;
        }
        for w in &s.words[1..] {
            let t = w.text.trim_start_matches('[');
            let t = t.split(['=', ']']).next().unwrap_or("");
            let t = t.trim_end_matches("...");
            if t.len() > 2 && t.starts_with("--") && !mentions_flag(&help, t) {
                errs.push(format!(
                    "{at}: {shown}: `{}` does not list {t}",
                    lead.join(" ")
                ));
            }
        }
        return;
    }
    let (code, _, stderr) = run_parse_only(&exe, &args);
    if fails_parse {
        if code != Some(2) {
            errs.push(format!(
                "{at}: {shown}: marked `# fails: parse` but flyloop's parser accepts it"
            ));
        }
        return;
    }
    if code == Some(0) {
        return;
    }
    let fragment_ok = inline
        && code == Some(2)
        && (!stderr.contains("error:")
            || stderr.contains("the following required arguments were not provided")
            || stderr.contains("requires a subcommand")
            || stderr.contains("a value is required for"));
    if !fragment_ok {
        errs.push(format!(
            "{at}: {shown}: flyloop refuses it: {}",
            first_error_line(&stderr)
        ));
    }
}

/// Whether `help` lists `flag` as a whole word.
fn mentions_flag(help: &str, flag: &str) -> bool {
    help.match_indices(flag).any(|(i, _)| {
        let after = help[i + flag.len()..].chars().next();
        let before = help[..i].chars().next_back();
        !after.is_some_and(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            && !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '-')
    })
}

/// The repository's top-level entries a docs path may start with.
fn top_level() -> BTreeSet<String> {
    std::fs::read_dir(root())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !matches!(n.as_str(), ".git" | "target" | "runs" | ".venv"))
        .collect()
}

/// The repository paths a piece of code names.
fn paths_in(text: &str, top: &BTreeSet<String>) -> Vec<String> {
    let mut v = Vec::new();
    let is_path_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-' | '/');
    for part in text.split(|c: char| !is_path_char(c)) {
        let p = part.trim_end_matches(['.', ',', ':']);
        let p = p.strip_prefix("./").unwrap_or(p);
        let Some((head, _)) = p.split_once('/') else {
            continue;
        };
        if !head.is_empty() && top.contains(head) {
            v.push(p.to_string());
        }
    }
    v
}

/// The words of a command that name files it reads: all but output-flag values and
/// redirection targets.
fn read_words(s: &Simple) -> Vec<String> {
    let mut v = Vec::new();
    let mut skip = false;
    for w in &s.words {
        if skip {
            skip = false;
            continue;
        }
        let t = w.text.as_str();
        if OUTPUT_FLAGS.contains(&t) {
            skip = true;
            continue;
        }
        if OUTPUT_FLAGS.iter().any(|f| t.starts_with(&format!("{f}="))) {
            continue;
        }
        v.push(w.text.clone());
    }
    v
}

/// Every problem of one page: commands, paths and links.
fn check_page(rel: &str, text: &str, commands: bool) -> Vec<String> {
    let root = root();
    let top = top_level();
    let page = parse_page(text);
    let mut errs = Vec::new();
    let dir = Path::new(rel).parent().unwrap_or(Path::new(""));
    let mut code: Vec<(usize, String, bool)> = page
        .shell
        .iter()
        .map(|(l, s)| (*l, s.clone(), false))
        .collect();
    code.extend(page.inline.iter().map(|(l, s)| (*l, s.clone(), true)));
    for (line, src, inline) in &code {
        let at = format!("{rel}:{line}");
        for s in split_shell(src) {
            if commands && (!*inline || src.trim_start().starts_with("flyloop")) {
                check_command(&s, *inline, &at, &mut errs);
            }
            if s.comment.as_deref().is_some_and(|c| c.starts_with("fails")) {
                continue;
            }
            for w in read_words(&s) {
                for p in paths_in(&w, &top) {
                    if !root.join(&p).exists() {
                        errs.push(format!("{at}: {p} does not exist"));
                    }
                }
            }
        }
    }
    for (line, src) in &page.other_code {
        for p in paths_in(src, &top) {
            if !root.join(&p).exists() {
                errs.push(format!("{rel}:{line}: {p} does not exist"));
            }
        }
    }
    for (line, target) in &page.links {
        if target.contains("://") || target.starts_with("mailto:") || target.is_empty() {
            continue;
        }
        let (file, frag) = match target.split_once('#') {
            Some((f, a)) => (f, Some(a)),
            None => (target.as_str(), None),
        };
        let path = if file.is_empty() {
            PathBuf::from(rel)
        } else {
            normalize(&dir.join(file))
        };
        if !file.is_empty() && !root.join(&path).exists() {
            errs.push(format!("{rel}:{line}: the link {target} leads nowhere"));
            continue;
        }
        if let Some(a) = frag {
            let anchors = if file.is_empty() {
                page.anchors.clone()
            } else {
                match std::fs::read_to_string(root.join(&path)) {
                    Ok(t) => parse_page(&t).anchors,
                    Err(_) => BTreeSet::new(),
                }
            };
            if !anchors.contains(a) {
                errs.push(format!(
                    "{rel}:{line}: the link {target}: {} has no heading #{a}",
                    path.display()
                ));
            }
        }
    }
    errs
}

/// `a/b/../c` as `a/c` (paths stay relative to the root).
fn normalize(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn assert_none(what: &str, errs: &[String]) {
    assert!(
        errs.is_empty(),
        "{what}: {} problem(s):\n{}",
        errs.len(),
        errs.join("\n")
    );
}

// ------------------------------------------------------------------------------ the tests

#[test]
fn every_flyloop_command_in_the_docs_parses_and_every_named_file_exists() {
    let mut errs = Vec::new();
    let mut commands = 0;
    for rel in pages() {
        let text = read(&rel);
        let page = parse_page(&text);
        commands += page
            .shell
            .iter()
            .chain(&page.inline)
            .flat_map(|(_, s)| split_shell(s))
            .filter(|s| s.words.first().is_some_and(|w| program(&w.text).is_some()))
            .count();
        errs.extend(check_page(&rel, &text, true));
    }
    assert_none("the docs", &errs);
    // The extraction found the docs' commands (a README and guide with dozens of them).
    assert!(commands > 50, "only {commands} commands found");
}

#[test]
fn every_guide_page_is_reachable_from_the_readme() {
    let all: BTreeSet<PathBuf> = pages().iter().map(PathBuf::from).collect();
    let mut seen: BTreeSet<PathBuf> = BTreeSet::new();
    let mut todo = VecDeque::from([PathBuf::from("README.md")]);
    while let Some(p) = todo.pop_front() {
        if !seen.insert(p.clone()) {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(root().join(&p)) else {
            continue;
        };
        let dir = p.parent().unwrap_or(Path::new("")).to_path_buf();
        for (_, target) in parse_page(&text).links {
            let file = target.split('#').next().unwrap_or("");
            if file.ends_with(".md") && !target.contains("://") {
                todo.push_back(normalize(&dir.join(file)));
            }
        }
    }
    let unreached: Vec<_> = all.difference(&seen).collect();
    assert!(
        unreached.is_empty(),
        "guide pages no link from README.md leads to: {unreached:?}"
    );
}

/// The checker itself, on a page written to be wrong: a misspelt flag in a code block, a
/// misspelt flag in a synopsis, a missing scenario, a dead link and a dead anchor are each
/// reported; a fragment in inline code, a command marked `# fails`, an output path and a
/// continued line are not; `# fails: parse` must really fail to parse.
#[test]
fn the_checker_catches_a_misspelt_flag_a_missing_file_and_a_dead_link() {
    let page = "\
# A page

```sh
flyloop run --in-proces
flyloop sweep scenarios/no-such-sweep.toml --out docs/not-yet-written
flyloop run --set clock.mode=wall \\
  --set fallback.policy=wait   # fails: refused when it runs
flyloop run --no-such-flag   # fails: parse
flyloop run --set run.wingbeats=5   # fails: parse
flyloop analyze floquet [--jsn]
```

Inline: `flyloop plot --heatmap Ts,Td` is a fragment, `flyloop bench physic` is not.
[a dead link](no-such-page.md), [a dead anchor](#no-such-heading), [a live one](#a-page).
";
    let errs = check_page("docs/guide/synthetic.md", page, true);
    let has = |s: &str| errs.iter().any(|e| e.contains(s));
    assert!(has("unexpected argument '--in-proces'"), "{errs:#?}");
    assert!(
        has("scenarios/no-such-sweep.toml does not exist"),
        "{errs:#?}"
    );
    assert!(!has("docs/not-yet-written"), "{errs:#?}");
    assert!(!has("fallback.policy=wait"), "{errs:#?}");
    assert!(!has("--no-such-flag"), "{errs:#?}");
    assert!(
        has("run --set run.wingbeats=5: marked `# fails: parse` but flyloop's parser accepts it"),
        "{errs:#?}"
    );
    assert!(has("does not list --jsn"), "{errs:#?}");
    assert!(!has("--heatmap"), "{errs:#?}");
    assert!(has("bench physic"), "{errs:#?}");
    assert!(has("no-such-page.md leads nowhere"), "{errs:#?}");
    assert!(has("has no heading #no-such-heading"), "{errs:#?}");
    assert!(!has("#a-page"), "{errs:#?}");
    assert_eq!(errs.len(), 7, "{errs:#?}");
}

/// The shell reading the docs rely on: quotes, continuations' joined words, comments,
/// redirections, loops and brackets of a synopsis.
#[test]
fn command_lines_are_split_as_the_shell_splits_them() {
    let words = |s: &Simple| s.words.iter().map(|w| w.text.clone()).collect::<Vec<_>>();
    let c = split_shell(
        "for ts in 1 2; do flyloop run --set 'processes.circuit=[\"a b\"]' --out x$ts; done",
    );
    assert_eq!(c.len(), 3);
    assert_eq!(
        words(&c[1]),
        [
            "flyloop",
            "run",
            "--set",
            "processes.circuit=[\"a b\"]",
            "--out",
            "x$ts"
        ]
    );
    let c = split_shell("flyloop sweep sbatch F --tasks 16 > job.sh   # and then sbatch");
    assert_eq!(
        words(&c[0]),
        ["flyloop", "sweep", "sbatch", "F", "--tasks", "16"]
    );
    assert_eq!(c[0].redirects, ["job.sh"]);
    assert_eq!(c[0].comment.as_deref(), Some("and then sbatch"));
    let c = split_shell("flyloop tethered [--aero dickinson1999|plate] [--json] && echo ok &");
    assert_eq!(c.len(), 2);
    assert!(c[0].words[2].bracket && !c[0].words[1].bracket);
    assert_eq!(c[0].words[3].text, "dickinson1999|plate]");
    let c = split_shell("FOO=1 ./target/release/flyloop run 2>&1");
    assert_eq!(words(&c[0]), ["./target/release/flyloop", "run"]);
}
