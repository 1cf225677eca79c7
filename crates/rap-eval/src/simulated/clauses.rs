//! A question read into clauses: each with its intent (where, where to, how many ...),
//! its focus items, where each word stands, and the text its cues are matched in.

use super::split::{RawClause, normalise};
use super::words::*;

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

/// The cues of asking where a thing is.
const WHERE_CUES: &str = "where location find kept stored";

/// The cues of asking how many or how much.
const AMOUNT_CUES: &str = "how many number quantity amount";

/// Phrases of a question (whole words) and the cue words each adds to its cue text, in
/// order: what a clause asks is matched against the facts' cues in that text.
const PHRASE_CUES: &[(&[&str], &str)] = &[
    (
        &[
            "shall",
            "would you like",
            "do you want",
            "want me to",
            "would you prefer",
            "do you prefer",
        ],
        "should want like prefer",
    ),
    (&["do you take", "do you like"], "want like"),
    (
        &["where", "location", "located", "find", "kept", "keep", "stored"],
        WHERE_CUES,
    ),
    (&["how many", "how much", "number of"], AMOUNT_CUES),
    (&["how long", "how much time"], "how long time duration"),
    // Asking leave is asking what to do ("Can I spray it on the wood?").
    (
        &[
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
        ],
        "should",
    ),
];

/// Phrases that ask about a setting, read last.
const LEVEL_CUES: &[(&[&str], &str)] = &[(
    &["full", "maximum", "max", "high", "low", "medium", "gentle"],
    "level setting",
)];

/// Phrases of a yes-or-no question asking whether a thing is there.
const THERE: &[&str] = &[
    "is there",
    "are there",
    "do you have",
    "do we have",
    "have you got",
];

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
        let mut t = self.asked_text();
        let asked = format!(" {t} ");
        let has = |p: &str| asked.contains(&format!(" {p} "));
        let said = |table: &'static [(&'static [&'static str], &'static str)]| {
            table
                .iter()
                .filter(|(phrases, _)| phrases.iter().any(|p| has(p)))
                .map(|(_, cues)| *cues)
                .collect::<Vec<_>>()
        };
        let mut cues = said(PHRASE_CUES);
        cues.extend(self.shape_cues(&has));
        cues.extend(said(LEVEL_CUES));
        for c in cues {
            t.push_str(" | ");
            t.push_str(c);
        }
        t
    }

    /// The clause's text as its cues are read in: a "where" inside it that is not asked
    /// ("put it back where I found it") is no cue, and "Should I store the carrots in the
    /// fridge?" is the robot's act, not where they are kept.
    fn asked_text(&self) -> String {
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
        let acting = self.tokens.first().is_some_and(|f| is(AUX, &f.word))
            && self.verb.as_ref().is_some_and(|v| is(&["store", "keep"], &v[0]));
        if acting {
            t = t.replacen(" store ", " put ", 1).replacen(" keep ", " put ", 1);
        }
        t
    }

    /// The cues the clause's shape adds, beyond its phrases (`has`: whether the asked
    /// text holds a phrase).
    fn shape_cues(&self, has: &dyn Fn(&str) -> bool) -> Vec<&'static str> {
        let mut out = Vec::new();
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
            out.push(AMOUNT_CUES);
        }
        let yes_no = words.first().is_some_and(|w| is(AUX, w));
        if yes_no {
            out.extend(self.yes_no_cues(&words, has));
        }
        // "Is it the dining table?": which one it is.
        let named = words.len() <= 6 && words.get(2).is_some_and(|w| is(&["the", "a", "your", "this"], w));
        if named && (words.starts_with(&["is", "it"]) || words.starts_with(&["is", "that"])) {
            out.push("which");
        }
        // Asking whether a thing is there asks where it is and which to use.
        if yes_no && THERE.iter().any(|w| has(w)) {
            out.push("where location find which have any");
        }
        if self.intent == Intent::Location {
            out.push(WHERE_CUES);
        }
        out
    }

    /// The cues of a yes-or-no question that offers alternatives: of where or with what,
    /// it asks which ("Should I boil it in the kettle or in a pot?"; alternatives of where
    /// to put a thing ask where it goes, not which it is); of how, how ("lengthwise or
    /// crosswise"); and "Should I use the plates from the cupboard left of the sink?" asks
    /// whether that is where they are.
    fn yes_no_cues(&self, words: &[&str], has: &dyn Fn(&str) -> bool) -> Vec<&'static str> {
        let mut out = Vec::new();
        let placing = self
            .verb
            .as_ref()
            .is_some_and(|v| v.iter().any(|f| is(PLACING, f)));
        let where_or_with = |w: &str| is(LOCATING, w) || w == "with" || w == "into";
        let offered = words.iter().enumerate().any(|(i, w)| {
            let next = at_word(words, i + 1);
            let thing = !next.is_empty()
                && !is(AUX, next)
                && !is(VERBS, next)
                && !is(PLACING, next)
                && !is(SUBJECTS, next);
            *w == "or"
                && (where_or_with(next)
                    || (thing && (i.saturating_sub(3)..i).any(|j| where_or_with(words[j]))))
        });
        let how = words.windows(3).any(|p| {
            p[1] == "or"
                && [p[0], p[2]]
                    .iter()
                    .all(|w| w.ends_with("wise") || (w.ends_with("ly") && w.len() > 4))
        });
        if !placing && offered {
            out.push("which what");
        }
        if how {
            out.push("how what");
        }
        if self.verb.as_ref().is_some_and(|v| v[0] == "use") && has("from the") {
            out.push(WHERE_CUES);
        }
        out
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
