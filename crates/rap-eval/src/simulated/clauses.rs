//! A question read into clauses: each with its intent (where, where to, how many ...),
//! its focus items, where each word stands, and the text its cues are matched in.

use super::words::*;

/// The longest question analysed; models do not ask longer ones, and the analysis is
/// quadratic in the clause length at worst.
pub(super) const MAX_QUESTION: usize = 2000;

/// What a clause asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Intent {
    /// Where something is ("where are the eggs", "where can I find ...").
    Location,
    /// Where something goes ("where should I put ...", "where should it go").
    Destination,
    /// How many or how much.
    Amount,
    /// How long, or when.
    Duration,
    /// "How hot", "how strong": a degree.
    Degree,
    /// Anything else: which, what, how, yes or no.
    Other,
}

/// Where in a clause a word is, for what it may say about the clause.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Place {
    /// Part of focus item n; the bool says whether it is the item's head (last) word.
    Focus(usize, bool),
    /// The options a clause lists ("round slices, sticks or cubes").
    Options,
    /// Neither focus nor mentioned in passing (the verb, the question words).
    Plain,
    /// Mentioned in passing: after a preposition or in a subordinate phrase.
    Passing,
}

/// One clause, analysed.
#[derive(Debug, Clone)]
pub(super) struct Clause {
    pub(super) text: String,
    pub(super) tokens: Vec<Token>,
    pub(super) places: Vec<Place>,
    pub(super) intent: Intent,
    /// Focus items as text (for the next clause's pronouns and for declining).
    pub(super) items: Vec<String>,
    /// Whether the focus is the clause's own (not a pronoun's antecedent).
    pub(super) own_focus: bool,
    /// The head words of its own focus items.
    pub(super) heads: Vec<Vec<String>>,
    /// Word forms of the verb after its subject ("should I *add* anything").
    pub(super) verb: Option<Vec<String>>,
    /// Whether the clause is a question word and at most a cue ("and how thick?").
    pub(super) elliptical: bool,
    /// Where a placing verb puts its focus ("into the kitchen bin").
    pub(super) destination: Option<Vec<String>>,
}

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

/// Splits a question into its clauses.
pub(super) fn raw_clauses(question: &str) -> Vec<RawClause> {
    let q = normalise(question);
    // Parentheses: questions become clauses of their own, examples name what a bare
    // "what" asks for, statements go, options stay with their clause.
    let mut main = String::new();
    let mut extra: Vec<(usize, RawClause)> = Vec::new();
    let mut examples: Vec<(usize, String)> = Vec::new();
    let mut options: Vec<(usize, String)> = Vec::new();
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
                    match parenthesis_kind(&p) {
                        Paren::Question => {
                            // "(if so, where is it)" follows up the clause, not its last word.
                            let follow_up = p.trim_start().starts_with("if so");
                            let antecedent = Some(last_phrase(&main)).filter(|a| !a.is_empty() && !follow_up);
                            let mut first = true;
                            for s in p.split(['?', ';']) {
                                for part in split_sentence(s) {
                                    let text = strip_lead(&part).to_string();
                                    if first
                                        && !starts_clause(
                                            &tokenize(&text)
                                                .iter()
                                                .map(|t| t.word.as_str())
                                                .collect::<Vec<_>>(),
                                        )
                                    {
                                        // "(waste bin or compost, and where is it)": the
                                        // fragment names what the question is about.
                                        first = false;
                                        extra.push((
                                            main.len(),
                                            RawClause {
                                                text: String::new(),
                                                antecedent: Some(text),
                                                options: None,
                                                example: None,
                                            },
                                        ));
                                        continue;
                                    }
                                    first = false;
                                    extra.push((
                                        main.len(),
                                        RawClause {
                                            text,
                                            antecedent: antecedent.clone(),
                                            options: None,
                                            example: None,
                                        },
                                    ));
                                }
                            }
                        }
                        Paren::Example => examples.push((main.trim_end().len(), p)),
                        Paren::Options => options.push((main.trim_end().len(), p)),
                        Paren::Inline => {
                            main.push(' ');
                            main.push_str(&p);
                            main.push(' ');
                        }
                        Paren::Statement => {}
                    }
                }
            }
            _ if depth > 0 => inner.push(c),
            _ => main.push(c),
        }
    }
    // Sentences: '?', '!', ';' and full stops end them; a sentence that does not end in
    // '?' and does not start like a question is a statement ("Otherwise I will ...").
    let mut out = Vec::new();
    let mut start = 0;
    let bytes: Vec<(usize, char)> = main.char_indices().collect();
    let mut bounds = Vec::new();
    for (n, &(i, c)) in bytes.iter().enumerate() {
        let next_space = bytes.get(n + 1).is_none_or(|&(_, d)| d.is_whitespace());
        if c == '?' || c == '!' || c == ';' || (c == '.' && next_space) {
            bounds.push((i, c == '?'));
        }
    }
    bounds.push((main.len(), false));
    let mut pending = extra.into_iter().peekable();
    for (end, asked) in bounds {
        let sentence = &main[start..end];
        let lead = strip_lead(sentence);
        let words: Vec<String> = tokenize(lead).into_iter().map(|t| t.word).collect();
        let w: Vec<&str> = words.iter().map(String::as_str).collect();
        let question = !w.is_empty() && (asked || starts_clause(&w) || w.first().is_some_and(|f| is(WH, f)));
        // Each clause with where it ends in `main`, so that a parenthesis goes to the
        // clause it was written in.
        let mut merged: Vec<(RawClause, usize)> = Vec::new();
        if question {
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
                // Fragments that start no clause ("round slices, sticks or cubes") stay
                // with the clause before them.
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
        }
        let owner = |at: usize, merged: &mut Vec<(RawClause, usize)>| -> Option<usize> {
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
            if let Some(k) = owner(*at, &mut merged) {
                merged[k].0.example = Some(p.clone());
            }
        }
        for (at, p) in &options {
            if let Some(k) = owner(*at, &mut merged) {
                merged[k].0.options = Some(p.clone());
            }
        }
        let merged: Vec<RawClause> = merged.into_iter().map(|(c, _)| c).collect();
        out.extend(merged);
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

/// Reads a noun phrase (or a list of them) from `at`: the items' token ranges.
pub(super) fn noun_phrases(tokens: &[Token], at: usize) -> Vec<(usize, usize)> {
    phrases_from(tokens, at, true)
}

/// `noun_phrases`, reading "a lot of X" as X only when `measures` (once: the X is read
/// without it, so that the reading stays linear).
pub(super) fn phrases_from(tokens: &[Token], mut at: usize, measures: bool) -> Vec<(usize, usize)> {
    let mut items = Vec::new();
    loop {
        // "one tea bag": "one" before a noun counts it; alone it is a pronoun.
        let counts_one = |at: usize| {
            tokens[at].word == "one"
                && tokens.get(at + 1).is_some_and(|t| {
                    !t.punct && !function_word(&t.word) && !is(&["and", "or", "that"], &t.word)
                })
        };
        while at < tokens.len()
            && !tokens[at].punct
            && ((is(DETS, &tokens[at].word) && !is(PRONOUNS, &tokens[at].word)) || counts_one(at))
        {
            at += 1;
        }
        let start = at;
        while at < tokens.len() {
            let w = tokens[at].word.as_str();
            // "the can", "the watering can": a noun, not the modal, unless a clause goes
            // on after it ("the plants can be watered").
            let next = tokens.get(at + 1).map_or("", |t| t.word.as_str());
            let noun_can = w == "can"
                && (at > start || at > 0 && is(DETS, &tokens[at - 1].word))
                && !(next == "be" || is(SUBJECTS, next) || is(PRONOUNS, next) || is(VERBS, next));
            let stop = !noun_can
                && (tokens[at].punct
                    || function_word(w)
                    || w == "and"
                    || w == "or"
                    || w == "that"
                    || (at > start && is(PARTICIPLES, w))
                    || (at > start && is(WANTING, w))
                    || (at > start && is(DETS, w))
                    || (at > start && is(PRONOUNS, w)));
            if stop {
                break;
            }
            at += 1;
            if at > start && is(PRONOUNS, w) {
                break;
            }
        }
        if at == start {
            break;
        }
        // "a lot of water", "what size of eggs": the measure names no thing; the item
        // is the thing after "of".
        let measured = (measures
            && at - start == 1
            && is(QUANTITIES, &tokens[start].word)
            && tokens.get(at).is_some_and(|t| t.word == "of"))
        .then(|| phrases_from(tokens, at + 1, false).first().map(|&(_, e)| e))
        .flatten();
        if let Some(e) = measured {
            at = e + 1;
        }
        items.push((start, at - 1));
        // A list goes on after a comma, "and" or "or" when a noun follows, not a verb.
        let mut next = at;
        while next < tokens.len()
            && (tokens[next].word == "," || tokens[next].word == "and" || tokens[next].word == "or")
        {
            next += 1;
        }
        if next == at || next >= tokens.len() {
            break;
        }
        let w = tokens[next].word.as_str();
        if tokens[next].punct || is(VERBS, w) || function_word(w) {
            break;
        }
        at = next;
        if items.len() >= 12 {
            break;
        }
    }
    items
}

/// The word at `i` of a word list, or "" past the end.
pub(super) fn at_word<'a>(words: &[&'a str], i: usize) -> &'a str {
    words.get(i).copied().unwrap_or_default()
}

/// The word at `i`, or "" past the end.
pub(super) fn at(words: &[String], i: usize) -> &str {
    words.get(i).map_or("", String::as_str)
}

/// What a clause asks for, from its first words.
pub(super) fn intent_of(words: &[String], colon: usize) -> Intent {
    let w = |i: usize| at(words, i);
    match w(0) {
        "where" => {
            // "Where would you like the carrots?": where they go.
            let wanted = is(&["would", "do"], w(1)) && w(2) == "you" && is(&["like", "want", "prefer"], w(3));
            let placing = wanted || (1..colon).any(|i| is(PLACING, w(i)) && !is(DETS, w(i - 1)));
            // "Where should I dry the clothes?": where to do an act, not where a thing is.
            let acting = is(AUX, w(1))
                && is(&["i", "we"], w(2))
                && !w(3).is_empty()
                && !is(
                    &[
                        "find", "get", "look", "search", "see", "buy", "keep", "store", "be", "have",
                        "start", "begin",
                    ],
                    w(3),
                )
                && !is(AUX, w(3))
                && !is(DETS, w(3));
            if placing || acting {
                Intent::Destination
            } else {
                Intent::Location
            }
        }
        "how" => match w(1) {
            "many" | "much" if is(&["time", "minutes", "seconds", "hours"], w(2)) => Intent::Duration,
            "many" | "much" => Intent::Amount,
            "long" => Intent::Duration,
            x if !x.is_empty() && !is(AUX, x) && !is(SUBJECTS, x) && x != "to" => Intent::Degree,
            _ => Intent::Other,
        },
        "when" => Intent::Duration,
        // "Which room are the eggs in?": where they are.
        "what" | "which" if is(PLACE_NOUNS, w(1)) && is(&["is", "are", "was", "were"], w(2)) => {
            Intent::Location
        }
        // "What should I do with the peels?": where they go.
        "what" if (1..colon).any(|i| w(i) == "do" && w(i + 1) == "with") => Intent::Destination,
        // "Are the eggs in the fridge?": where they are, asked as yes or no.
        "is" | "are" | "was" | "were" if w(1) != "there" && !is(SUBJECTS, w(1)) && !is(INDEFINITE, w(1)) => {
            // A place after the preposition: "plugged in, or ..." says nothing of where.
            let placed = (2..colon)
                .take_while(|&i| w(i) != "to" && !is(PLACING, w(i)))
                .any(|i| {
                    is(LOCATING, w(i)) && !w(i + 1).is_empty() && !is(&["or", "and", ",", "first"], w(i + 1))
                });
            if placed { Intent::Location } else { Intent::Other }
        }
        _ => Intent::Other,
    }
}

/// The index of the verb after a subject at `s`, past auxiliaries and "want me to",
/// "need to", "please".
pub(super) fn verb_after(words: &[String], s: usize) -> usize {
    let w = |i: usize| at(words, i);
    let mut v = s + 1;
    loop {
        match w(v) {
            x if is(AUX, x) => v += 1,
            "please" | "me" | "to" | "not" | "also" | "just" | "still" | "really" | "first" | "then"
            | "maybe" | "perhaps" | "actually" | "ever" => v += 1,
            "want" | "like" | "need" | "have" if matches!(w(v + 1), "me" | "to") => v += 1,
            _ => return v,
        }
    }
}

/// The focus of a clause's own words (`n` of them): the noun after the question word,
/// after "there", after the first auxiliary, or after the clause's verb. `None` for a
/// bare "what" that asks for a tool ("What should I stir the eggs with?").
pub(super) fn focus_of(tokens: &[Token], words: &[String], n: usize) -> Option<Vec<(usize, usize)>> {
    let w = |i: usize| at(words, i);
    let tokens = &tokens[..n];
    let after_wh = match (w(0), w(1)) {
        // "Which room are the eggs in?": the eggs.
        ("what" | "which", x) if is(PLACE_NOUNS, x) && is(&["is", "are", "was", "were"], w(2)) => Some(3),
        ("how", "many" | "much") => Some(2),
        ("what" | "which", "kind" | "type" | "sort") if w(2) == "of" => Some(3),
        // "what kind: chicken or duck?": the kind of what the clause before was about.
        ("what" | "which", "kind" | "type" | "sort") => None,
        ("what" | "which", _) => Some(1),
        // "(tell me) where the eggs are kept"
        ("where" | "when", x) if is(DETS, x) => Some(1),
        _ => None,
    };
    if let Some(i) = after_wh
        .filter(|&i| i < n && !is(AUX, w(i)) && !is(SUBJECTS, w(i)) && !tokens[i].punct && w(i) != "to")
    {
        let focus = noun_phrases(tokens, i);
        if !focus.is_empty() {
            return Some(focus);
        }
    }
    if let Some(i) = (1..n).find(|&i| w(0) == "what" && w(i) == "do" && w(i + 1) == "with") {
        let focus = noun_phrases(tokens, i + 2);
        if !focus.is_empty() {
            return Some(focus);
        }
    }
    let instrument = is(&["what", "which"], w(0))
        && tokens
            .last()
            .is_some_and(|t| is(&["with", "in", "on", "into", "for"], &t.word))
        && !(1..n).any(|i| w(i) == "do" && w(i + 1) == "with");
    if instrument {
        return None;
    }
    let start = usize::from(is(WH, w(0)));
    if let Some(i) = (start..n).find(|&i| w(i) == "there" && i > 0 && is(AUX, w(i - 1))) {
        return Some(noun_phrases(tokens, i + 1));
    }
    if let Some(a) = (start..n)
        .find(|&i| is(AUX, w(i)))
        .filter(|&a| a + 1 < n && !is(SUBJECTS, w(a + 1)))
    {
        let focus = noun_phrases(tokens, a + 1);
        if let Some(&(_, e)) = focus.last() {
            // "Where can the robot find the eggs?": a noun followed by a verb and its
            // object is the subject; the object is what is asked about.
            let v = e + 1;
            // "the clothes that need washing": a relative clause, not a verb.
            let verb = v < n
                && !tokens[v].punct
                && !is(PREPS, w(v))
                && !is(AUX, w(v))
                && !is(MARKERS, w(v))
                && !is(&["that", "which", "who"], w(v));
            let object = if verb && !is(&["be", "been"], w(v)) {
                noun_phrases(tokens, v + 1)
            } else {
                Vec::new()
            };
            return Some(if object.is_empty() { focus } else { object });
        }
    }
    let Some(s) = (0..n).find(|&i| is(SUBJECTS, w(i))) else {
        return Some(Vec::new());
    };
    let mut o = verb_after(words, s) + 1;
    // "wash or peel the carrots": the second verb has the object.
    if is(&["or", "and"], w(o)) && o + 1 < n && !is(DETS, w(o + 1)) {
        o += 2;
    }
    while o < n && is(PARTICLES, w(o)) {
        o += 1;
    }
    Some(if o <= n {
        noun_phrases(tokens, o.min(n))
    } else {
        Vec::new()
    })
}

impl Clause {
    pub(super) fn analyse(raw: &RawClause, topic: &Option<Vec<String>>) -> Clause {
        let mut text = raw.text.clone();
        let own_len = text.len();
        if let Some(o) = &raw.options {
            text.push_str(" : ");
            text.push_str(o);
        }
        let mut tokens = tokenize(&text);
        let own_tokens = tokens.iter().filter(|t| t.start < own_len).count();
        let colon = tokens.iter().position(|t| t.word == ":").unwrap_or(tokens.len());
        let words: Vec<String> = tokens.iter().map(|t| t.word.clone()).collect();
        let w = |i: usize| at(&words, i);
        let intent = intent_of(&words, colon);
        let n = own_tokens.min(colon);
        let found = focus_of(&tokens, &words, n);
        let instrument = found.is_none();
        let elliptical =
            found.as_ref().is_some_and(Vec::is_empty) && n <= 3 && !(0..n).any(|i| is(SUBJECTS, w(i)));
        let focus = found.unwrap_or_default();
        // "(for) how many minutes": a measure of time names no thing; the clause is about
        // what the clause before it was.
        let pronoun = focus.iter().all(|&(s, e)| {
            s == e && (is(PRONOUNS, w(s)) || is(&["minutes", "seconds", "hours", "minute"], w(s)))
        });
        // "Do you want it with milk?": after a pronoun the phrase is what is asked.
        let bare_pronoun = !focus.is_empty() && pronoun;
        let mut places = vec![Place::Plain; tokens.len()];
        for p in places.iter_mut().skip(colon) {
            *p = Place::Options;
        }
        // Mentioned in passing: the noun after a preposition, whatever follows a
        // subordinate marker ("to beat the eggs", "before cutting them"), and in a
        // question for a tool every noun.
        for i in 0..n {
            let x = w(i);
            let infinitive =
                x == "to" && !is(DETS, w(i + 1)) && !is(SUBJECTS, w(i + 1)) && !is(PRONOUNS, w(i + 1));
            let marker = is(MARKERS, x)
                || (infinitive && !(i > 0 && is(&["me", "want", "need", "like", "have", "going"], w(i - 1))));
            if marker && i > 0 {
                for p in &mut places[i..n] {
                    *p = Place::Passing;
                }
                break;
            }
            if is(PREPS, x) && !infinitive && !bare_pronoun && i > 0 {
                // "Do you take it with milk, sugar or lemon?": alternatives offered in a
                // yes-or-no question are what it asks.
                let phrases = noun_phrases(&tokens[..n], i + 1);
                let offered = phrases.len() >= 2 && is(AUX, w(0));
                let place = if offered { Place::Options } else { Place::Passing };
                for (s, e) in phrases {
                    for p in &mut places[s..=e] {
                        *p = place;
                    }
                }
            }
        }
        let verb_at = (0..n)
            .find(|&i| is(SUBJECTS, w(i)))
            .map(|s| verb_after(&words, s))
            .filter(|&v| v < n && !tokens[v].punct);
        if instrument {
            // "What should I clean the table with?": what the act needs, so the act itself
            // ("clean") still names a fact ("cleaning" cloth).
            for (j, p) in places.iter_mut().enumerate().take(n).skip(1) {
                if Some(j) != verb_at {
                    *p = Place::Passing;
                }
            }
        }
        let mut items: Vec<String> = Vec::new();
        let mut heads = Vec::new();
        if !pronoun {
            for (k, &(s, e)) in focus.iter().enumerate() {
                for (j, p) in places.iter_mut().enumerate().take(e + 1).skip(s) {
                    *p = Place::Focus(k, j == e);
                }
                // With its determiner, so that a decline reads "the spatula".
                let from = if s > 0 && is(DETS, w(s - 1)) { s - 1 } else { s };
                items.push(text[tokens[from].start..tokens[e].end].to_string());
                if !is(INDEFINITE, &tokens[e].word) {
                    heads.push(tokens[e].stems.clone());
                }
            }
        }
        // A pronoun, a bare "what" with an example, or no focus at all: the focus is the
        // example, the phrase a parenthesis follows, or what the clause before was about
        // (nothing, after a question for a tool that names none).
        let borrowed = if !pronoun {
            None
        } else if let Some(e) = &raw.example {
            Some(vec![strip_example(e)])
        } else if let Some(a) = &raw.antecedent {
            Some(vec![a.clone()])
        } else if instrument {
            Some(Vec::new())
        } else {
            topic.clone()
        };
        for (k, item) in borrowed.iter().flatten().enumerate() {
            let offset = text.len() + 3;
            text.push_str(" | ");
            text.push_str(item);
            let added = tokenize(item);
            let last = added.len().saturating_sub(1);
            for (j, mut t) in added.into_iter().enumerate() {
                t.start += offset;
                t.end += offset;
                tokens.push(t);
                places.push(Place::Focus(k, j == last));
            }
            items.push(item.clone());
        }
        let verb = verb_at.map(|v| tokens[v].stems.clone());
        let placing = verb.as_ref().is_some_and(|v| v.iter().any(|f| is(PLACING, f)));
        let destination = focus
            .last()
            .filter(|&&(s, _)| placing && !pronoun && verb_at.is_some_and(|v| v < s))
            .and_then(|&(_, e)| (e + 1..n).find(|&i| is(&["into", "in", "on", "onto"], w(i))))
            .map(|p| {
                noun_phrases(&tokens[..n], p + 1)
                    .iter()
                    .map(|&(s, e)| text[tokens[s].start..tokens[e].end].to_string())
                    .collect::<Vec<_>>()
            })
            .filter(|d| !d.is_empty());
        Clause {
            text,
            tokens,
            places,
            intent,
            items,
            own_focus: !pronoun,
            heads,
            verb,
            elliptical,
            destination,
        }
    }

    /// The text cues are matched in: the clause with the ways people ask put in the words
    /// the scenario files use ("shall" for "should", "do you keep" for "kept" ...).
    pub(super) fn cue_text(&self) -> String {
        // A "where" inside the clause that is not asked ("put it back where I found it")
        // is no cue.
        let relative = self
            .text
            .split(' ')
            .enumerate()
            .any(|(i, w)| i > 0 && w == "where");
        let mut t = if relative {
            let mut words: Vec<&str> = self.text.split(' ').collect();
            for (i, w) in words.iter_mut().enumerate() {
                if i > 0 && *w == "where" {
                    *w = "there";
                }
            }
            words.join(" ")
        } else {
            self.text.clone()
        };
        // "Should I store the carrots in the fridge?" is the robot's act, not where they
        // are kept.
        let acting = self.tokens.first().is_some_and(|f| is(AUX, &f.word))
            && self.verb.as_ref().is_some_and(|v| is(&["store", "keep"], &v[0]));
        if acting {
            t = t.replacen(" store ", " put ", 1).replacen(" keep ", " put ", 1);
        }
        let asked = format!(" {t} ");
        let has = |p: &str| asked.contains(&format!(" {p} "));
        let mut add = |words: &str| {
            t.push_str(" | ");
            t.push_str(words);
        };
        if has("shall")
            || has("would you like")
            || has("do you want")
            || has("want me to")
            || has("would you prefer")
            || has("do you prefer")
        {
            add("should want like prefer");
        }
        if has("do you take") || has("do you like") {
            add("want like");
        }
        if ["where", "location", "located", "find", "kept", "keep", "stored"]
            .iter()
            .any(|w| has(w))
        {
            add("where location find kept stored");
        }
        if has("how many") || has("how much") || has("number of") {
            add("how many number quantity amount");
        }
        if has("how long") || has("how much time") {
            add("how long time duration");
        }
        // Asking leave is asking what to do ("Can I spray it on the wood?").
        if [
            "can i",
            "could i",
            "may i",
            "is it ok",
            "is it okay",
            "is it fine",
            "is it alright",
            "do i need",
            "must i",
            "do i have to",
            "is it safe",
            "am i allowed",
        ]
        .iter()
        .any(|w| has(w))
        {
            add("should");
        }
        // Naming a number of things, or enough of one, asks how many ("Would two carrots be
        // enough?"); a number of minutes does not.
        let words: Vec<&str> = self
            .text
            .split(|c: char| !c.is_alphanumeric())
            .filter(|w| !w.is_empty())
            .collect();
        let counted = words.windows(2).any(|p| {
            let number = p[0].chars().all(|c| c.is_ascii_digit()) || is(COUNTS, p[0]);
            number && !is(MEASURES, p[1]) && !is(&["of", "or", "and", "to", "more", "less", "fewer"], p[1])
        }) || words.last().is_some_and(|w| is(COUNTS, w));
        // "a little" counts only as an amount ("a little of it", "or just a little"), not
        // as "warm it a little first".
        let a_little = has("a little of") || self.text.ends_with("a little");
        if counted || has("enough") || has("a lot") || a_little || has("a few") || has("a couple") {
            add("how many number quantity amount");
        }
        // A yes-or-no question that offers alternatives of where or with what asks which
        // ("Should I boil it in the kettle or in a pot?"); alternatives of where to put a
        // thing ask where it goes, not which it is.
        let yes_no = words.first().is_some_and(|w| is(AUX, w));
        let placing = self
            .verb
            .as_ref()
            .is_some_and(|v| v.iter().any(|f| is(PLACING, f)));
        let where_or_with = |w: &str| is(LOCATING, w) || w == "with" || w == "into";
        let offered = words.iter().enumerate().any(|(i, w)| {
            let next = at_word(&words, i + 1);
            let thing = !next.is_empty()
                && !is(AUX, next)
                && !is(VERBS, next)
                && !is(PLACING, next)
                && !is(SUBJECTS, next);
            *w == "or"
                && (where_or_with(next)
                    || (thing && (i.saturating_sub(3)..i).any(|j| where_or_with(words[j]))))
        });
        // "lengthwise or crosswise": alternatives of how.
        let how = words.windows(3).any(|p| {
            p[1] == "or"
                && [p[0], p[2]]
                    .iter()
                    .all(|w| w.ends_with("wise") || (w.ends_with("ly") && w.len() > 4))
        });
        if yes_no && !placing && offered {
            add("which what");
        }
        if yes_no && how {
            add("how what");
        }
        // "Should I use the plates from the cupboard left of the sink?" asks whether that
        // is where they are.
        if yes_no && self.verb.as_ref().is_some_and(|v| v[0] == "use") && has("from the") {
            add("where location find kept stored");
        }
        // "Is it the dining table?": which one it is.
        let named = words.len() <= 6 && words.get(2).is_some_and(|w| is(&["the", "a", "your", "this"], w));
        if named && (words.starts_with(&["is", "it"]) || words.starts_with(&["is", "that"])) {
            add("which");
        }
        // Asking whether a thing is there asks where it is and which to use.
        if yes_no
            && [
                "is there",
                "are there",
                "do you have",
                "do we have",
                "have you got",
            ]
            .iter()
            .any(|w| has(w))
        {
            add("where location find which have any");
        }
        if self.intent == Intent::Location {
            add("where location find kept stored");
        }
        if ["full", "maximum", "max", "high", "low", "medium", "gentle"]
            .iter()
            .any(|w| has(w))
        {
            add("level setting");
        }
        t
    }
}

pub(super) fn strip_example(e: &str) -> String {
    let t = e.trim();
    for lead in ["for example ", "such as ", "like "] {
        if let Some(r) = t.strip_prefix(lead) {
            return r.trim().to_string();
        }
    }
    t.to_string()
}

/// The noun phrase a command is about ("Make scrambled egg." → "scrambled egg"): what a
/// first pronoun refers to.
pub(super) fn command_topic(command: &str) -> Option<Vec<String>> {
    let text = normalise(command);
    let tokens = tokenize(&text);
    let items = noun_phrases(&tokens, 1);
    (!items.is_empty()).then(|| {
        items
            .iter()
            .map(|&(s, e)| text[tokens[s].start..tokens[e].end].to_string())
            .collect()
    })
}
