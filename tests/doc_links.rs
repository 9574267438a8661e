//! Every relative link in README.md and docs/*.md resolves to a file or folder of the
//! repository. Links are Markdown's inline links and images, `[text](target)` and
//! `![alt](target)`, and reference definitions, `[label]: target`; code blocks and code spans are
//! not read. Web and mail links (`http:`, `https:`, `mailto:`) and pure `#anchor` links are
//! skipped; a `#fragment` is stripped and the rest resolved from the folder of the file that
//! holds the link. The failure message lists every broken link with its file and line.

use std::path::{Path, PathBuf};

/// The Markdown files whose links are checked: README.md and every docs/*.md.
fn documents(root: &Path) -> Vec<PathBuf> {
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/ exists")
        .map(|e| e.expect("a readable docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    files
}

/// The line without its code spans (text between runs of backticks of equal length).
fn without_code_spans(line: &str) -> String {
    let b = line.as_bytes();
    let mut out = String::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'`' {
            let mut n = 0;
            while i + n < b.len() && b[i + n] == b'`' {
                n += 1;
            }
            let fence = &line[i..i + n];
            // The closing run of the same length, if any; an unclosed run is literal text.
            if let Some(k) = line[i + n..].find(fence) {
                out.push(' ');
                i += n + k + n;
                continue;
            }
            out.push_str(fence);
            i += n;
            continue;
        }
        let c = line[i..].chars().next().expect("a char at a char boundary");
        out.push(c);
        i += c.len_utf8();
    }
    out
}

/// The link targets of one line of text (code spans already removed): inline links and
/// images `[..](target "title")`, and a reference definition `[label]: target`.
fn targets(line: &str) -> Vec<String> {
    let mut v = Vec::new();
    let trimmed = line.trim_start();
    if let Some(rest) = trimmed.strip_prefix('[') {
        if let Some(k) = rest.find("]:") {
            if !rest[..k].contains('[') {
                if let Some(t) = rest[k + 2..].split_whitespace().next() {
                    v.push(t.trim_start_matches('<').trim_end_matches('>').to_string());
                }
            }
        }
    }
    let mut rest = line;
    while let Some(k) = rest.find("](") {
        let tail = &rest[k + 2..];
        // The target runs to the parenthesis that closes the link (balanced inner ones).
        let mut depth = 0usize;
        let mut end = None;
        for (j, c) in tail.char_indices() {
            match c {
                '(' => depth += 1,
                ')' if depth == 0 => {
                    end = Some(j);
                    break;
                }
                ')' => depth -= 1,
                _ => {}
            }
        }
        let Some(end) = end else { break };
        let inner = tail[..end].trim();
        let target = if let Some(r) = inner.strip_prefix('<') {
            r.split('>').next().unwrap_or("").to_string()
        } else {
            inner.split_whitespace().next().unwrap_or("").to_string()
        };
        v.push(target);
        rest = &tail[end..];
    }
    v
}

/// `%xx` escapes decoded (a link to "a%20b.md" names the file "a b.md").
fn percent_decoded(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Every link target of a Markdown text, with its line number, outside fenced code blocks.
fn links(text: &str) -> Vec<(usize, String)> {
    let mut v = Vec::new();
    let mut fence: Option<String> = None;
    for (n, line) in text.lines().enumerate() {
        let t = line.trim_start();
        let marker: String = t.chars().take_while(|&c| c == '`' || c == '~').collect();
        if marker.len() >= 3 && (marker.chars().all(|c| c == '`') || marker.chars().all(|c| c == '~')) {
            match &fence {
                None => fence = Some(marker),
                Some(open) if marker.starts_with(open.as_str()) && t[marker.len()..].trim().is_empty() => fence = None,
                _ => {}
            }
            continue;
        }
        if fence.is_some() {
            continue;
        }
        for target in targets(&without_code_spans(line)) {
            v.push((n + 1, target));
        }
    }
    v
}

/// Whether a target is checked here (a relative path), and the path part of it.
fn local_path(target: &str) -> Option<String> {
    let lower = target.to_ascii_lowercase();
    if target.is_empty()
        || target.starts_with('#')
        || lower.starts_with("http://")
        || lower.starts_with("https://")
        || lower.starts_with("mailto:")
    {
        return None;
    }
    let path = target.split('#').next().unwrap_or("");
    let path = path.split('?').next().unwrap_or("");
    (!path.is_empty()).then(|| percent_decoded(path))
}

#[test]
fn every_relative_link_in_the_docs_resolves() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut broken = Vec::new();
    let mut checked = 0usize;
    for file in documents(root) {
        let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let dir = file.parent().expect("a file has a folder");
        for (line, target) in links(&text) {
            let Some(path) = local_path(&target) else { continue };
            checked += 1;
            let resolved = if let Some(abs) = path.strip_prefix('/') { root.join(abs) } else { dir.join(&path) };
            if !resolved.exists() {
                let rel = file.strip_prefix(root).unwrap_or(&file).display().to_string();
                broken.push(format!("{rel}:{line}: ({target}) -> {} does not exist", resolved.display()));
            }
        }
    }
    assert!(broken.is_empty(), "{} broken link(s) of {checked}:\n{}", broken.len(), broken.join("\n"));
    assert!(checked > 0, "no relative link found in README.md and docs/*.md");
}

#[test]
fn the_link_reader_finds_links_and_skips_code() {
    let text = "See [the CLI](docs/cli.md#exit-codes) and ![fig](validation/figures/a.png \"A\").\n\
                Not `[code](x.md)` nor [web](https://example.org) nor [here](#top).\n\
                ```\n[in a fence](fenced.md)\n```\n\
                [ref]: docs/model.md\n\
                [nested (parens)](a_(b).md) and [spaced](<my file.md>) and [esc](a%20b.md)\n";
    let got: Vec<(usize, String)> = links(text);
    let want: Vec<(usize, String)> = vec![
        (1, "docs/cli.md#exit-codes".into()),
        (1, "validation/figures/a.png".into()),
        (2, "https://example.org".into()),
        (2, "#top".into()),
        (6, "docs/model.md".into()),
        (7, "a_(b).md".into()),
        (7, "my file.md".into()),
        (7, "a%20b.md".into()),
    ];
    assert_eq!(got, want);
    let local: Vec<Option<String>> = want.iter().map(|(_, t)| local_path(t)).collect();
    assert_eq!(
        local,
        vec![
            Some("docs/cli.md".into()),
            Some("validation/figures/a.png".into()),
            None,
            None,
            Some("docs/model.md".into()),
            Some("a_(b).md".into()),
            Some("my file.md".into()),
            Some("a b.md".into()),
        ]
    );
}
