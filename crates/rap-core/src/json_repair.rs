//! Finding and mending JSON inside model replies: code fences, prose around it, trailing
//! commas, comments, curly quotes, Python literals and replies cut off mid-value.

use serde_json::Value;

/// One JSON value found in a reply, with how it had to be mended.
#[derive(Debug, Clone, PartialEq)]
pub struct FoundJson {
    /// The parsed value.
    pub value: Value,
    /// Byte range of the source text in the reply.
    pub span: std::ops::Range<usize>,
    /// What was mended to parse it (empty when it parsed as it was).
    pub repairs: Vec<&'static str>,
}

/// All top-level JSON objects and arrays in `text`, in order, mended where needed.
/// Fenced blocks come first when there are any, since models put the real answer there.
///
/// Linear in the length of `text`: every candidate costs a scan of its text, so the scans
/// share one budget of a few times the reply's length. A hostile reply (say 100 000 `{`)
/// uses it up after a handful of candidates instead of scanning to its end from each.
pub fn find_json(text: &str) -> Vec<FoundJson> {
    find_json_counted(text).0
}

/// [`find_json`], and how many bytes it scanned in all: never more than
/// [`max_scan`]`(text.len())`, which is what keeps parsing linear.
pub fn find_json_counted(text: &str) -> (Vec<FoundJson>, usize) {
    let limit = max_scan(text.len());
    let mut budget = Budget(limit);
    let mut found = Vec::new();
    let fenced = fenced_blocks(text);
    for &(start, end) in &fenced {
        let body = &text[start..end];
        if let Some(rel) = body.find(['[', '{']) {
            let (end_rel, closed) = scan_value(body, rel, &mut budget);
            if let Some((value, repairs)) = parse_budgeted(&body[rel..end_rel], closed, &mut budget) {
                found.push(FoundJson {
                    value,
                    span: start + rel..start + end_rel,
                    repairs,
                });
            }
        }
    }
    // Spans of values found in fences, in order; `next_fence` walks them once.
    let fenced_spans: Vec<std::ops::Range<usize>> = found.iter().map(|f| f.span.clone()).collect();
    let mut next_fence = 0;
    let mut pos = 0;
    while let Some(rel) = text[pos..].find(['[', '{']) {
        if budget.spent() {
            break;
        }
        let start = pos + rel;
        while next_fence < fenced_spans.len() && fenced_spans[next_fence].end <= start {
            next_fence += 1;
        }
        if fenced_spans.get(next_fence).is_some_and(|s| s.contains(&start)) {
            pos = fenced_spans[next_fence].end;
            continue;
        }
        let (end, closed) = scan_value(text, start, &mut budget);
        if let Some((value, repairs)) = parse_budgeted(&text[start..end], closed, &mut budget) {
            found.push(FoundJson {
                value,
                span: start..end,
                repairs,
            });
            pos = end;
        } else {
            pos = start + 1;
        }
    }
    (found, limit - budget.0)
}

/// The most bytes [`find_json`] scans for a reply of `len` bytes.
pub fn max_scan(len: usize) -> usize {
    SCAN_FACTOR.saturating_mul(len).saturating_add(SCAN_SLACK)
}

/// How many times its length a reply may be scanned in all, plus a fixed allowance, so
/// that short replies with many small candidates are never cut short.
const SCAN_FACTOR: usize = 8;
const SCAN_SLACK: usize = 1 << 14;

/// Bytes left to scan.
struct Budget(usize);

impl Budget {
    fn take(&mut self, n: usize) {
        self.0 = self.0.saturating_sub(n);
    }

    fn spent(&self) -> bool {
        self.0 == 0
    }
}

/// Byte ranges of the bodies of ``` fenced blocks (an unclosed fence runs to the end).
fn fenced_blocks(text: &str) -> Vec<(usize, usize)> {
    let mut blocks = Vec::new();
    let mut pos = 0;
    while let Some(rel) = text[pos..].find("```") {
        let open = pos + rel + 3;
        // Skip the info string (`json`, `JSON`, ...) up to the end of the line.
        let body_start = text[open..].find('\n').map_or(text.len(), |n| open + n + 1);
        let close = text[body_start..]
            .find("```")
            .map_or(text.len(), |n| body_start + n);
        blocks.push((body_start, close));
        pos = (close + 3).min(text.len());
        if close >= text.len() {
            break;
        }
    }
    blocks
}

/// From an opening bracket at `start`, the end of its value and whether it closed.
/// Strings are respected, so brackets inside them do not count.
fn scan_value(text: &str, start: usize, budget: &mut Budget) -> (usize, bool) {
    let (end, closed) = scan_to_close(text, start);
    budget.take(end - start);
    (end, closed)
}

/// Where a scan stands relative to JSON strings: fed the text one character at a time,
/// it says whether each one is structure (outside every string; quotes are not). Bytes
/// can be fed as characters too: no byte of a multi-byte character is a quote or `\\`.
#[derive(Default)]
struct Strings {
    inside: bool,
    escaped: bool,
}

impl Strings {
    fn structural(&mut self, c: char) -> bool {
        if self.inside {
            match c {
                _ if self.escaped => self.escaped = false,
                '\\' => self.escaped = true,
                '"' => self.inside = false,
                _ => {}
            }
            false
        } else if c == '"' {
            self.inside = true;
            false
        } else {
            true
        }
    }
}

fn scan_to_close(text: &str, start: usize) -> (usize, bool) {
    let mut depth = 0usize;
    let mut strings = Strings::default();
    for (i, &b) in text.as_bytes().iter().enumerate().skip(start) {
        if !strings.structural(char::from(b)) {
            continue;
        }
        match b {
            b'[' | b'{' => depth += 1,
            b']' | b'}' => {
                depth = depth.saturating_sub(1);
                if depth == 0 {
                    return (i + 1, true);
                }
            }
            _ => {}
        }
    }
    (text.len(), false)
}

/// Parses `src` as JSON, mending what models commonly get wrong. `closed` says whether the
/// brackets balanced; when not, the value is closed where it was cut off. Linear in the
/// length of `src`.
pub fn parse_lenient(src: &str, closed: bool) -> Option<(Value, Vec<&'static str>)> {
    parse_budgeted(src, closed, &mut Budget(usize::MAX))
}

/// How many complete objects, counted back from the cut, a cut-off value may be closed
/// after before it is closed as it stands.
const CUT_TRIES: usize = 4;

fn parse_budgeted(src: &str, closed: bool, budget: &mut Budget) -> Option<(Value, Vec<&'static str>)> {
    if budget.spent() {
        return None;
    }
    budget.take(src.len());
    if let Ok(v) = serde_json::from_str::<Value>(src) {
        return Some((v, Vec::new()));
    }
    let mut repairs = Vec::new();
    let fixed = normalise(src, &mut repairs);
    if closed {
        let mended = strip_trailing_commas(&fixed, &mut repairs);
        return serde_json::from_str::<Value>(&mended).ok().map(|v| (v, repairs));
    }
    // Cut off: keep what is complete. First try ending after one of the last whole objects
    // (so a half-written step is dropped, not kept with a cut-off value), then close as it is.
    for pos in object_ends(&fixed).into_iter().rev().take(CUT_TRIES) {
        if budget.spent() {
            return None;
        }
        budget.take(pos);
        let head = close_truncated(&fixed[..pos]);
        let head = strip_trailing_commas(&head, &mut repairs);
        if let Ok(v) = serde_json::from_str::<Value>(&head) {
            repairs.push(CUT_OFF_ITEM);
            return Some((v, repairs));
        }
    }
    let mended = strip_trailing_commas(&close_truncated(&fixed), &mut repairs);
    repairs.push(CUT_OFF);
    serde_json::from_str::<Value>(&mended).ok().map(|v| (v, repairs))
}

/// The repair said of a value cut off after a complete item.
pub const CUT_OFF_ITEM: &str = "closed a reply that was cut off, dropping its incomplete last item";
/// The repair said of a value cut off and closed where it stopped.
pub const CUT_OFF: &str = "closed a reply that was cut off";

impl FoundJson {
    /// Whether the value was cut off and had to be closed by the repairer.
    pub fn cut_off(&self) -> bool {
        self.repairs.iter().any(|r| *r == CUT_OFF || *r == CUT_OFF_ITEM)
    }
}

/// Byte offsets just past each `}` that closes an object, outside strings, in order.
fn object_ends(src: &str) -> Vec<usize> {
    let mut strings = Strings::default();
    src.bytes()
        .enumerate()
        .filter(|&(_, b)| strings.structural(char::from(b)) && b == b'}')
        .map(|(i, _)| i + 1)
        .collect()
}

/// Curly quotes, comments and Python literals outside strings.
fn normalise(src: &str, repairs: &mut Vec<&'static str>) -> String {
    let mut out = String::with_capacity(src.len());
    let chars: Vec<char> = src.chars().collect();
    let mut i = 0;
    let mut in_str = false;
    let mut escaped = false;
    let note = |r: &'static str, repairs: &mut Vec<&'static str>| {
        if !repairs.contains(&r) {
            repairs.push(r);
        }
    };
    while i < chars.len() {
        let c = chars[i];
        if in_str {
            match c {
                _ if escaped => escaped = false,
                '\\' => escaped = true,
                '"' | '\u{201d}' => {
                    in_str = false;
                    if c != '"' {
                        note("replaced curly quotes", repairs);
                    }
                    out.push('"');
                    i += 1;
                    continue;
                }
                '\n' => {
                    // A raw newline inside a string is invalid JSON; keep it as an escape.
                    out.push_str("\\n");
                    note("escaped line breaks inside strings", repairs);
                    i += 1;
                    continue;
                }
                _ => {}
            }
            out.push(c);
            i += 1;
            continue;
        }
        match c {
            '"' | '\u{201c}' | '\u{201d}' => {
                if c != '"' {
                    note("replaced curly quotes", repairs);
                }
                in_str = true;
                out.push('"');
            }
            '/' if chars.get(i + 1) == Some(&'/') => {
                while i < chars.len() && chars[i] != '\n' {
                    i += 1;
                }
                note("removed comments", repairs);
                continue;
            }
            '/' if chars.get(i + 1) == Some(&'*') => {
                i += 2;
                while i + 1 < chars.len() && !(chars[i] == '*' && chars[i + 1] == '/') {
                    i += 1;
                }
                i += 2;
                note("removed comments", repairs);
                continue;
            }
            c if c.is_ascii_alphabetic() => {
                let start = i;
                while i < chars.len() && chars[i].is_ascii_alphanumeric() {
                    i += 1;
                }
                let word: String = chars[start..i].iter().collect();
                let mapped = match word.as_str() {
                    "None" | "NULL" | "Null" => "null",
                    "True" | "TRUE" => "true",
                    "False" | "FALSE" => "false",
                    w => w,
                };
                if mapped != word {
                    note("replaced Python literals", repairs);
                }
                out.push_str(mapped);
                continue;
            }
            _ => out.push(c),
        }
        i += 1;
    }
    out
}

/// Removes commas that stand right before a closing bracket, outside strings.
fn strip_trailing_commas(src: &str, repairs: &mut Vec<&'static str>) -> String {
    let mut out = String::with_capacity(src.len());
    let mut strings = Strings::default();
    let chars: Vec<char> = src.chars().collect();
    for (i, &c) in chars.iter().enumerate() {
        if strings.structural(c) && c == ',' {
            let next = chars[i + 1..].iter().find(|c| !c.is_whitespace());
            if matches!(next, Some(']') | Some('}') | None) {
                if !repairs.contains(&"removed trailing commas") {
                    repairs.push("removed trailing commas");
                }
                continue;
            }
        }
        out.push(c);
    }
    out
}

/// Closes an unterminated string and every open bracket, dropping a dangling key or comma.
fn close_truncated(src: &str) -> String {
    let mut stack = Vec::new();
    let mut strings = Strings::default();
    for c in src.chars() {
        if !strings.structural(c) {
            continue;
        }
        match c {
            '[' => stack.push(']'),
            '{' => stack.push('}'),
            ']' | '}' => {
                stack.pop();
            }
            _ => {}
        }
    }
    let mut out = src.to_string();
    if strings.inside {
        out.push('"');
    }
    // A value cut right after `"key":` or a comma cannot be closed as it is: complete it.
    let trimmed = out.trim_end();
    if trimmed.ends_with(':') {
        out = format!("{trimmed} null");
    } else if trimmed.ends_with(',') {
        out = trimmed.trim_end_matches(',').to_string();
    }
    while let Some(c) = stack.pop() {
        out.push(c);
    }
    out
}
