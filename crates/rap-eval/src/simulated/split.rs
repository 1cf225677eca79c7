//! A question split into its clauses before they are analysed: sentences, clauses
//! within them, and what parentheses add (questions of their own, examples, options).

use super::words::*;

/// The longest question analysed; models do not ask longer ones, and the analysis is
/// quadratic in the clause length at worst.
pub(super) const MAX_QUESTION: usize = 2000;

/// A sentence's clauses before analysis: text, and the antecedent a parenthesised question
/// refers to.
pub(super) struct RawClause {
    pub(super) text: String,
    pub(super) antecedent: Option<String>,
    pub(super) options: Option<String>,
    pub(super) example: Option<String>,
}

pub(super) fn normalise(question: &str) -> String {
    let mut q: String = question
        .chars()
        .take(MAX_QUESTION)
        .collect::<String>()
        .to_lowercase();
    for (from, to) in [
        ("’", "'"),
        ("‘", "'"),
        ("“", "\""),
        ("”", "\""),
        ("e.g.,", "for example"),
        ("e.g.", "for example"),
        ("i.e.", "that is"),
        ("and/or", "or"),
        (" & ", " and "),
        ("*", " "),
        ("for how long", "how long"),
        // Ways of saying how things are arranged.
        ("laid out", "arranged"),
        ("be placed", "be arranged"),
        ("lay out the places", "arrange the places"),
    ] {
        q = q.replace(from, to);
    }
    // A negated question asks about the same thing ("Shouldn't I peel them?"): the
    // auxiliary is kept, the negation dropped.
    for (from, to) in [
        ("won't", "will"),
        ("can't", "can"),
        ("cannot", "can"),
        ("shan't", "shall"),
        ("n't", ""),
    ] {
        q = q.replace(from, to);
    }
    q
}

pub(super) fn starts_clause(words: &[&str]) -> bool {
    match words {
        [] => false,
        [w, ..] if is(WH, w) => true,
        // "(and) into what size of pieces?", "for how many people?"
        [p, w, ..] if is(PREPS, p) && is(WH, w) => true,
        ["if", "so", ..] => true,
        [a, b, ..] if is(AUX, a) => {
            is(SUBJECTS, b)
                || is(PRONOUNS, b)
                || is(INDEFINITE, b)
                || is(DETS, b)
                || *b == "there"
                || *b == "he"
                || *b == "she"
        }
        _ => false,
    }
}

/// Splits a sentence (already without its parentheses) into clause texts.
pub(super) fn split_sentence(sentence: &str) -> Vec<String> {
    let tokens = tokenize(sentence);
    let words: Vec<&str> = tokens.iter().map(|t| t.word.as_str()).collect();
    let mut cuts = Vec::new();
    for i in 1..tokens.len() {
        let after = if words[i] == "and" || words[i] == "or" {
            i + 1
        } else {
            i
        };
        let sep = tokens[i].punct || words[i] == "and" || words[i] == "or";
        if sep && after < words.len() {
            let next = if tokens[after].punct { after + 1 } else { after };
            let next = if next < words.len() && (words[next] == "and" || words[next] == "or") {
                next + 1
            } else {
                next
            };
            if next < words.len() && starts_clause(&words[next..]) {
                cuts.push((tokens[i].start, tokens[next].start));
            }
        }
    }
    let mut out = Vec::new();
    let mut from = 0;
    for (end, next) in cuts {
        if end > from {
            out.push(sentence[from..end].to_string());
        }
        from = next.max(from);
    }
    out.push(sentence[from..].to_string());
    out.into_iter()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

/// Drops what is not a question from the start of a clause: "if so,", "if I should peel
/// them,", "otherwise", "please", "could you tell me".
pub(super) fn strip_lead(mut s: &str) -> &str {
    loop {
        let t = s.trim_start_matches([' ', ',', ':', '-']);
        let next = if let Some(r) = t.strip_prefix("if so ") {
            r
        } else if t.starts_with("if ") {
            match t.find(',') {
                Some(i) => &t[i + 1..],
                None => t,
            }
        } else {
            let mut rest = t;
            for lead in [
                "and ",
                "also ",
                "or ",
                "but ",
                "so ",
                "then ",
                "otherwise ",
                "please ",
                "could you tell me ",
                "can you tell me ",
                "tell me ",
                "let me know ",
                "do you know ",
                "in that case ",
            ] {
                if let Some(r) = rest.strip_prefix(lead) {
                    rest = r;
                    break;
                }
            }
            // "For how many people ...": the preposition says nothing of what is asked.
            if let Some((p, r)) = rest.split_once(' ')
                && is(PREPS, p)
                && r.split(' ').next().is_some_and(|w| is(WH, w))
            {
                rest = r;
            }
            rest
        };
        if next.len() == s.len() {
            return t;
        }
        s = next;
    }
}

/// What a parenthesis holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Paren {
    /// "(where is it)": a question of its own.
    Question,
    /// "(for example a spatula)": what a bare "what" asks for.
    Example,
    /// "(If there is none, I will ...)": not asked.
    Statement,
    /// "(or fork)": part of the sentence.
    Inline,
    /// "(round slices, sticks, cubes)": the options its clause lists.
    Options,
}

pub(super) fn parenthesis_kind(p: &str) -> Paren {
    let t = p.trim();
    let words: Vec<String> = tokenize(t).into_iter().map(|t| t.word).collect();
    let w: Vec<&str> = words.iter().map(String::as_str).collect();
    if t.ends_with('?')
        || w.first().is_some_and(|f| is(WH, f))
        || w.starts_with(&["if", "so"])
        || w.windows(2).any(|x| is(&["and", "or"], x[0]) && is(WH, x[1]))
    {
        Paren::Question
    } else if w.starts_with(&["for", "example"])
        || w.starts_with(&["such", "as"])
        || w.first() == Some(&"like")
    {
        Paren::Example
    } else if w
        .first()
        .is_some_and(|f| is(&["if", "otherwise", "i", "i'll"], f))
        || w.windows(2).any(|x| x == ["i", "will"])
    {
        Paren::Statement
    } else if w.first().is_some_and(|f| is(&["or", "and"], f)) {
        Paren::Inline
    } else {
        Paren::Options
    }
}

/// The last few content words before a position: what a parenthesis right after it is
/// about ("the trash bin (where is it)").
pub(super) fn last_phrase(text: &str) -> String {
    let tokens = tokenize(text);
    let mut words = Vec::new();
    for t in tokens.iter().rev() {
        if t.punct
            || is(PREPS, &t.word)
            || is(AUX, &t.word)
            || is(SUBJECTS, &t.word)
            || is(DETS, &t.word)
            || is(WH, &t.word)
        {
            if !words.is_empty() {
                break;
            }
            continue;
        }
        words.push(t.word.clone());
        if words.len() == 3 {
            break;
        }
    }
    words.reverse();
    words.join(" ")
}

/// What a question's parentheses hold, taken out of its main text: questions of their
/// own (after the clause they were written in, by where they stood in `main`), examples
/// and options (by where they stood, for the clause that owns them).
#[derive(Default)]
struct Parenthesised {
    main: String,
    extra: Vec<(usize, RawClause)>,
    examples: Vec<(usize, String)>,
    options: Vec<(usize, String)>,
}

/// Takes the parentheses out: questions become clauses of their own, examples name what
/// a bare "what" asks for, statements go, options stay with their clause.
fn parentheses(q: &str) -> Parenthesised {
    let mut out = Parenthesised::default();
    let mut depth = 0usize;
    let mut inner = String::new();
    for c in q.chars() {
        match c {
            '(' | '[' => {
                if depth > 0 {
                    inner.push(' ');
                }
                depth += 1;
            }
            ')' | ']' if depth > 0 => {
                depth -= 1;
                if depth == 0 {
                    let p = std::mem::take(&mut inner);
                    let at = out.main.trim_end().len();
                    match parenthesis_kind(&p) {
                        Paren::Question => question_in_parentheses(&p, &out.main, &mut out.extra),
                        Paren::Example => out.examples.push((at, p)),
                        Paren::Options => out.options.push((at, p)),
                        Paren::Inline => {
                            out.main.push(' ');
                            out.main.push_str(&p);
                            out.main.push(' ');
                        }
                        Paren::Statement => {}
                    }
                }
            }
            _ if depth > 0 => inner.push(c),
            _ => out.main.push(c),
        }
    }
    out
}

/// The clauses of a question in parentheses, each after the clause before it in `main`.
fn question_in_parentheses(p: &str, main: &str, extra: &mut Vec<(usize, RawClause)>) {
    // "(if so, where is it)" follows up the clause, not its last word.
    let follow_up = p.trim_start().starts_with("if so");
    let antecedent = Some(last_phrase(main)).filter(|a| !a.is_empty() && !follow_up);
    let mut first = true;
    for s in p.split(['?', ';']) {
        for part in split_sentence(s) {
            let text = strip_lead(&part).to_string();
            let starts = starts_clause(
                &tokenize(&text)
                    .iter()
                    .map(|t| t.word.as_str())
                    .collect::<Vec<_>>(),
            );
            let clause = if first && !starts {
                // "(waste bin or compost, and where is it)": the fragment names what the
                // question is about.
                RawClause {
                    text: String::new(),
                    antecedent: Some(text),
                    options: None,
                    example: None,
                }
            } else {
                RawClause {
                    text,
                    antecedent: antecedent.clone(),
                    options: None,
                    example: None,
                }
            };
            first = false;
            extra.push((main.len(), clause));
        }
    }
}

/// Where the sentences of `main` end, and whether each ends in '?': '?', '!', ';' and
/// full stops end them; the text's end ends the last.
fn sentence_ends(main: &str) -> Vec<(usize, bool)> {
    let chars: Vec<(usize, char)> = main.char_indices().collect();
    let mut bounds = Vec::new();
    for (n, &(i, c)) in chars.iter().enumerate() {
        let next_space = chars.get(n + 1).is_none_or(|&(_, d)| d.is_whitespace());
        if c == '?' || c == '!' || c == ';' || (c == '.' && next_space) {
            bounds.push((i, c == '?'));
        }
    }
    bounds.push((main.len(), false));
    bounds
}

/// The clauses of one question sentence (`lead`, ending at `end` in `main`), each with
/// where it ends in `main`, so that a parenthesis goes to the clause it was written in.
/// Fragments that start no clause ("round slices, sticks or cubes") stay with the clause
/// before them.
fn sentence_clauses(lead: &str, end: usize) -> Vec<(RawClause, usize)> {
    let mut merged: Vec<(RawClause, usize)> = Vec::new();
    let mut from = 0;
    for c in split_sentence(lead) {
        let at = lead[from..]
            .find(c.as_str())
            .map_or(lead.len(), |i| from + i + c.len());
        from = at.min(lead.len());
        let end_in_main = end - (lead.len() - from);
        let text = strip_lead(&c).to_string();
        let cw: Vec<String> = tokenize(&text).into_iter().map(|t| t.word).collect();
        let cw: Vec<&str> = cw.iter().map(String::as_str).collect();
        match merged.last_mut() {
            Some((last, last_end)) if !starts_clause(&cw) => {
                last.text.push_str(", ");
                last.text.push_str(&text);
                *last_end = end_in_main;
            }
            _ => merged.push((
                RawClause {
                    text,
                    antecedent: None,
                    options: None,
                    example: None,
                },
                end_in_main,
            )),
        }
    }
    merged
}

/// Splits a question into its clauses. A sentence that does not end in '?' and does not
/// start like a question is a statement ("Otherwise I will ...") and gives none.
pub(super) fn raw_clauses(question: &str) -> Vec<RawClause> {
    let Parenthesised {
        main,
        extra,
        examples,
        options,
    } = parentheses(&normalise(question));
    let mut out = Vec::new();
    let mut start = 0;
    let mut pending = extra.into_iter().peekable();
    for (end, asked) in sentence_ends(&main) {
        let lead = strip_lead(&main[start..end]);
        let words: Vec<String> = tokenize(lead).into_iter().map(|t| t.word).collect();
        let w: Vec<&str> = words.iter().map(String::as_str).collect();
        let question = !w.is_empty() && (asked || starts_clause(&w) || w.first().is_some_and(|f| is(WH, f)));
        let mut merged = if question {
            sentence_clauses(lead, end)
        } else {
            Vec::new()
        };
        let owner = |at: usize, merged: &[(RawClause, usize)]| -> Option<usize> {
            if at < start || at > end || merged.is_empty() {
                return None;
            }
            Some(
                merged
                    .iter()
                    .position(|(_, e)| at <= *e)
                    .unwrap_or(merged.len() - 1),
            )
        };
        for (at, p) in &examples {
            if let Some(k) = owner(*at, &merged) {
                merged[k].0.example = Some(p.clone());
            }
        }
        for (at, p) in &options {
            if let Some(k) = owner(*at, &merged) {
                merged[k].0.options = Some(p.clone());
            }
        }
        out.extend(merged.into_iter().map(|(c, _)| c));
        while pending.peek().is_some_and(|(at, _)| *at <= end) {
            if let Some((_, c)) = pending.next() {
                out.push(c);
            }
        }
        start = (end + 1).min(main.len());
    }
    out.extend(pending.map(|(_, c)| c));
    out
}
