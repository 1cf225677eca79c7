//! The simulated person: answers a model's question from a scenario's facts the way a
//! careful person who knows only those facts would, part by part.
//!
//! The scenario format (`../shared/scenarios/README.md`) gives each fact `about` and `cues`
//! patterns; its baseline rule (a question that matches one of each is about the fact) is
//! crude with the compound, polite questions real models ask. This module keeps those
//! fields as the only source of what a fact is about and refines how they are read
//! (`docs/evaluation.md`, "The simulated person"):
//!
//! 1. A question is split into clauses ("Where are the carrots, and how many should I
//!    cut?"); statements ("Otherwise I will use the kitchen knife.") and conditions ("If
//!    so, ...") are dropped; a parenthesised question gets its own clause.
//! 2. Each clause has an intent (where something is, where something goes, how many, how
//!    long, which, how, yes or no) and a focus: the things it asks about ("the eggs, the
//!    frying pan and the plate"). A pronoun ("where is it") takes the focus of the clause
//!    before it, the first clause the command's object.
//! 3. A fact answers a clause when one of its `cues` is in the clause and one of its
//!    `about` entries names the focus (the head noun before a modifier), the clause's
//!    verb, or the options it lists, never a word only mentioned in passing (after a
//!    preposition or in "to beat the eggs"). Plain entries match word forms (`carrot`
//!    matches "carrots", `peel` "peeled" but not "peeler"); entries with regex syntax
//!    are regexes as the format says.
//! 4. The answer's form must fit the intent: "where is the plate" is not answered by "Put
//!    them on a plate ...", "how many" needs an amount, "how long" a duration.
//! 5. Each focus item gets at most one fact; a clause with no item answered gets its
//!    single best fact. Items and clauses no fact covers are declined in the answer.

use crate::model::BoxFuture;
use crate::person::Person;
use crate::scenario::{Fact, pattern};
use crate::session::Ask;
use regex::Regex;

/// The longest question analysed; models do not ask longer ones, and the analysis is
/// quadratic in the clause length at worst.
const MAX_QUESTION: usize = 2000;

// Word classes of the small grammar the analysis needs.
const DETS: &[&str] = &[
    "the", "a", "an", "some", "any", "your", "my", "our", "his", "her", "its", "their", "each", "every",
    "all", "both", "only", "just", "another", "other", "more", "also", "two", "three", "four", "five",
];
const PRONOUNS: &[&str] = &[
    "it", "they", "them", "one", "ones", "this", "that", "these", "those", "what", "which", "kind", "type",
    "sort",
];
/// Words that stand for something not yet named: a focus of their own, but no noun to
/// check a fact against.
const INDEFINITE: &[&str] = &["anything", "something", "everything", "nothing", "any", "some"];
const SUBJECTS: &[&str] = &["i", "we", "you", "me"];
const WH: &[&str] = &[
    "where", "what", "which", "how", "who", "whom", "whose", "when", "why",
];
const AUX: &[&str] = &[
    "is", "are", "was", "were", "be", "am", "do", "does", "did", "can", "could", "should", "shall", "would",
    "will", "may", "might", "must", "have", "has",
];
const PREPS: &[&str] = &[
    "in", "on", "into", "onto", "from", "for", "with", "of", "at", "under", "above", "below", "behind",
    "beside", "between", "by", "near", "inside", "next", "without", "over", "through", "off", "across",
    "around", "out", "to", "instead",
];
/// Nouns of where a thing is ("which room", "what cupboard").
const PLACE_NOUNS: &[&str] = &[
    "room", "cupboard", "drawer", "shelf", "cabinet", "place", "part", "fridge",
];
/// Prepositions that say where a thing is.
const LOCATING: &[&str] = &[
    "in",
    "on",
    "inside",
    "under",
    "above",
    "below",
    "behind",
    "beside",
    "near",
    "next",
    "at",
    "underneath",
];
const MARKERS: &[&str] = &[
    "before", "after", "when", "while", "because", "until", "once", "than", "unless", "whether", "if", "so",
];
const PLACING: &[&str] = &[
    "put", "place", "leave", "bring", "take", "throw", "serve", "hang", "carry", "move", "set", "deliver",
    "return", "go", "drop", "lay",
];
const PARTICIPLES: &[&str] = &[
    "kept", "stored", "located", "found", "placed", "go", "goes", "belong", "belongs", "stay", "stays", "be",
    "sit", "sits", "lie", "lies", "hang", "hangs", "end", "live", "lives",
];
const PARTICLES: &[&str] = &[
    "out",
    "away",
    "up",
    "down",
    "back",
    "off",
    "first",
    "too",
    "again",
    "now",
    "then",
    "later",
    "directly",
    "as",
    "well",
    "afterwards",
    "afterward",
    "beforehand",
    "together",
    "enough",
    "not",
];
const VERBS: &[&str] = &[
    "add", "leave", "put", "bring", "take", "use", "make", "cut", "cook", "serve", "stir", "beat", "wash",
    "peel", "wipe", "clean", "spray", "boil", "pour", "throw", "move", "place", "set", "get", "go", "keep",
    "dry", "heat", "fry", "season", "crack", "mix", "whisk", "stay", "fill", "rinse", "open", "close",
];
/// Verbs of wanting or needing, which end the noun phrase before them ("do the carrots
/// need peeling").
const WANTING: &[&str] = &["need", "needs", "want", "wants", "require", "requires"];
/// Words that measure or classify what follows their "of" ("a lot of water", "what size
/// of eggs").
const QUANTITIES: &[&str] = &[
    "lot", "lots", "bit", "couple", "pinch", "dash", "handful", "piece", "pieces", "slice", "slices",
    "spoonful", "amount", "number", "quantity", "kind", "kinds", "type", "types", "sort", "size", "variety",
    "brand", "drop", "splash",
];
const NUMBER_WORDS: &[&str] = &[
    "one",
    "two",
    "three",
    "four",
    "five",
    "six",
    "seven",
    "eight",
    "nine",
    "ten",
    "twelve",
    "half",
    "pinch",
    "little",
    "bit",
    "few",
    "handful",
    "dash",
    "drop",
    "spoon",
    "teaspoon",
    "tablespoon",
    "several",
    "dozen",
    "cup",
    "glass",
];

fn is(list: &[&str], w: &str) -> bool {
    list.contains(&w)
}

/// A word that ends a noun phrase: a preposition, an auxiliary, a question word, a
/// subject, a subordinate marker or a particle.
fn function_word(w: &str) -> bool {
    [PREPS, AUX, WH, SUBJECTS, MARKERS, PARTICLES]
        .iter()
        .any(|list| is(list, w))
}

/// The forms a word may stand for: itself and what is left once an inflection is taken
/// off (plural, past, -ing), so that `carrot` matches "carrots" and `serve` "serving",
/// but `peel` does not match "peeler" nor `cup` "cupboard".
fn stems(w: &str) -> Vec<String> {
    let mut out = vec![w.to_string()];
    let mut add = |s: String| {
        if s.chars().count() >= 3 && !out.contains(&s) {
            out.push(s);
        }
    };
    let undouble = |s: &str| {
        let b = s.as_bytes();
        (b.len() >= 2
            && b[b.len() - 1].is_ascii_alphabetic()
            && b[b.len() - 1] == b[b.len() - 2]
            && !b"aeiousl".contains(&b[b.len() - 1]))
        .then(|| s[..s.len() - 1].to_string())
    };
    if let Some(s) = w.strip_suffix("'s") {
        add(s.into());
    }
    if let Some(s) = w.strip_suffix("ies").or_else(|| w.strip_suffix("ied")) {
        add(format!("{s}y"));
    }
    if let Some(s) = w.strip_suffix("ves") {
        add(format!("{s}f"));
        add(format!("{s}fe"));
    }
    if let Some(s) = w.strip_suffix("es") {
        add(s.into());
    }
    if let Some(s) = w.strip_suffix('s').filter(|s| !s.ends_with('s')) {
        add(s.into());
    }
    for suffix in ["ed", "ing"] {
        if let Some(s) = w.strip_suffix(suffix).filter(|s| s.len() >= 3) {
            add(s.into());
            add(format!("{s}e"));
            if let Some(u) = undouble(s) {
                add(u);
            }
        }
    }
    if let Some(s) = w.strip_suffix('d').filter(|s| s.ends_with('e')) {
        add(s.into());
    }
    // "refill", "reheat": the act again.
    if let Some(s) = w.strip_prefix("re").filter(|s| is(VERBS, s) || is(PLACING, s)) {
        add(s.into());
    }
    out
}

fn same_word(a: &[String], b: &[String]) -> bool {
    a.iter().any(|x| b.contains(x))
}

/// One word of a clause, or a comma or colon (which the noun-phrase reader needs).
#[derive(Debug, Clone)]
struct Token {
    word: String,
    stems: Vec<String>,
    start: usize,
    end: usize,
    punct: bool,
}

fn tokenize(text: &str) -> Vec<Token> {
    let mut tokens = Vec::new();
    let mut start = None;
    let push = |tokens: &mut Vec<Token>, s: usize, e: usize| {
        let word = text[s..e].trim_matches(|c| c == '\'' || c == '-').to_string();
        if !word.is_empty() {
            tokens.push(Token {
                stems: stems(&word),
                word,
                start: s,
                end: e,
                punct: false,
            });
        }
    };
    for (i, c) in text.char_indices() {
        if c.is_alphanumeric() || c == '\'' || c == '-' {
            start.get_or_insert(i);
            continue;
        }
        if let Some(s) = start.take() {
            push(&mut tokens, s, i);
        }
        if c == ',' || c == ':' || c == '|' {
            tokens.push(Token {
                word: c.to_string(),
                stems: Vec::new(),
                start: i,
                end: i + 1,
                punct: true,
            });
        }
    }
    if let Some(s) = start {
        push(&mut tokens, s, text.len());
    }
    tokens
}

/// How a fact's `about` or `cues` entry is matched.
#[derive(Debug, Clone)]
enum Matcher {
    /// A plain word or phrase: word forms in sequence.
    Words(Vec<Vec<String>>, bool),
    /// An entry with regex syntax, as the scenario format defines it.
    Regex(Regex),
    /// A regex that matches anything ("." in tasks made from benchmark rows).
    Any,
}

impl Matcher {
    fn new(entry: &str) -> Option<Self> {
        let plain = entry
            .chars()
            .all(|c| c.is_alphanumeric() || c == ' ' || c == '\'' || c == '-');
        if plain && !entry.trim().is_empty() {
            let words: Vec<Vec<String>> = tokenize(&entry.to_lowercase())
                .iter()
                .map(|t| t.stems.clone())
                .collect();
            // Phrases that end in a particle or start with a preposition may have words in
            // between ("put the cloth back", "when I am done", "on the kitchen table");
            // others are fixed ("how many", "cut carrot", not "cut all the carrots").
            let gaps = words.first().is_some_and(|w| is(PREPS, &w[0]))
                || words
                    .last()
                    .is_some_and(|w| is(PARTICLES, &w[0]) || is(&["done", "finished", "ready"], &w[0]));
            return Some(Matcher::Words(words, gaps));
        }
        let re = pattern(entry).ok()?;
        Some(
            if re.is_match("") || (re.is_match("x") && re.is_match("0") && re.is_match(" ")) {
                Matcher::Any
            } else {
                Matcher::Regex(re)
            },
        )
    }

    /// The token ranges (first, last inclusive) where the entry matches, within `allowed`.
    fn find(&self, text: &str, tokens: &[Token]) -> Vec<(usize, usize)> {
        match self {
            Matcher::Any => (!tokens.is_empty()).then_some((0, 0)).into_iter().collect(),
            Matcher::Regex(re) => re
                .find_iter(text)
                .filter_map(|m| {
                    let first = tokens.iter().position(|t| t.end > m.start())?;
                    let last = tokens.iter().rposition(|t| t.start < m.end()).unwrap_or(first);
                    Some((first, last.max(first)))
                })
                .collect(),
            Matcher::Words(words, gaps) => {
                let mut out = Vec::new();
                for start in 0..tokens.len() {
                    if tokens[start].punct || !same_word(&tokens[start].stems, &words[0]) {
                        continue;
                    }
                    let mut at = start;
                    let mut ok = true;
                    for w in &words[1..] {
                        // "put the cloth and the spray back": a particle may come after a
                        // whole list.
                        let particle = words.last().is_some_and(|l| is(PARTICLES, &l[0]));
                        let limit = match (*gaps, particle) {
                            (false, _) => 1,
                            (true, true) => 6,
                            (true, false) => 3,
                        };
                        match (1..=limit)
                            .map(|d| at + d)
                            .take_while(|&j| j < tokens.len() && !tokens[j].punct)
                            .find(|&j| same_word(&tokens[j].stems, w))
                        {
                            Some(j) => at = j,
                            None => {
                                ok = false;
                                break;
                            }
                        }
                    }
                    if ok {
                        out.push((start, at));
                    }
                }
                out
            }
        }
    }

    /// Whether the entry is this very word, not another form of it.
    fn is_exact(&self, word: &str) -> bool {
        matches!(self, Matcher::Words(w, _) if w.len() == 1 && w[0][0] == word)
    }

    fn is_any(&self) -> bool {
        matches!(self, Matcher::Any)
    }

    /// Whether the entry starts with a preposition or a time word ("on the table",
    /// "after", "when done"): those name what a phrase is about, so they count even where
    /// a plain noun would only be mentioned in passing.
    fn is_phrase_word(&self) -> bool {
        matches!(self, Matcher::Words(w, _) if w.first().is_some_and(|f| is(PREPS, &f[0]) || is(MARKERS, &f[0]) || f[0] == "afterwards"))
    }

    fn len(&self) -> usize {
        match self {
            Matcher::Words(w, _) => w.len() * 4,
            Matcher::Regex(r) => r.as_str().len().min(12),
            Matcher::Any => 0,
        }
    }
}

/// What a clause asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Intent {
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

/// What form an answer has, to check that it fits the intent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum AnswerForm {
    /// "Yes, ..." / "No, ...".
    YesNo,
    /// "Put ...", "Bring ...": where something goes.
    Placing,
    /// "Use the ... in the ...".
    Use,
    /// "The X is in the ...".
    Where,
    /// "I mean the ...": which thing is meant, nothing about where it is or goes.
    Choice,
    /// Anything else.
    Other,
}

fn answer_form(words: &[&str]) -> AnswerForm {
    let first = words.iter().copied().find(|w| *w != "please").unwrap_or_default();
    if first == "yes" || first == "no" {
        return AnswerForm::YesNo;
    }
    if is(PLACING, first) {
        return AnswerForm::Placing;
    }
    if first == "use" {
        return AnswerForm::Use;
    }
    if words.len() > 1 && words[0] == "i" && words[1] == "mean" {
        return AnswerForm::Choice;
    }
    let locates = words
        .windows(2)
        .any(|w| is(&["is", "are"], w[0]) && is(PREPS, w[1]));
    if locates {
        AnswerForm::Where
    } else {
        AnswerForm::Other
    }
}

fn has_amount(words: &[&str]) -> bool {
    words
        .iter()
        .any(|w| w.chars().any(|c| c.is_ascii_digit()) || is(NUMBER_WORDS, w))
}

fn has_duration(words: &[&str]) -> bool {
    words.iter().any(|w| {
        w.starts_with("minute")
            || w.starts_with("second")
            || w.starts_with("hour")
            || *w == "min"
            || *w == "until"
    })
}

/// Whether a fact's answer can answer a clause of this intent.
fn fits(intent: Intent, f: &Known) -> bool {
    match intent {
        // "Yes, two glasses from the shelf above the sink" says where they are too.
        // A time says nothing of where a thing is or goes.
        _ if matches!(intent, Intent::Location | Intent::Destination) && f.duration => false,
        Intent::Location => match f.form {
            AnswerForm::YesNo => f.locates,
            AnswerForm::Placing | AnswerForm::Choice => false,
            _ => true,
        },
        Intent::Destination => !matches!(
            f.form,
            AnswerForm::YesNo | AnswerForm::Where | AnswerForm::Use | AnswerForm::Choice
        ),
        Intent::Amount => f.amount,
        Intent::Duration => f.duration,
        Intent::Degree => matches!(f.form, AnswerForm::Other),
        Intent::Other => true,
    }
}

/// A fact ready for matching.
#[derive(Debug, Clone)]
struct Known {
    id: String,
    about: Vec<Matcher>,
    cues: Vec<Matcher>,
    answer: String,
    form: AnswerForm,
    /// Whether the answer gives an amount ("Two carrots.", "A pinch of salt").
    amount: bool,
    /// Whether it is only an amount, in three words or fewer ("Two carrots.").
    only_amount: bool,
    /// Whether it gives a duration ("for about 3 minutes").
    duration: bool,
    /// Whether it says where something is ("from the shelf above the sink").
    locates: bool,
    /// Word forms of the answer.
    answer_stems: Vec<Vec<String>>,
    /// Word forms of the answer's first content word: its act in "Yes, peel them first".
    act: Option<Vec<String>>,
    /// Word forms the fact's answer and `about` entries use.
    words: Vec<Vec<String>>,
    /// Word forms of its plain cues ("high", "medium", "low").
    cue_words: Vec<Vec<String>>,
    /// Whether the answer's object is a pronoun ("Bring it to me"), so that it can be
    /// about any of the task's things.
    pronoun_object: bool,
}

impl Known {
    fn catch_all(&self) -> bool {
        self.about.iter().all(Matcher::is_any) && self.cues.iter().all(Matcher::is_any)
    }

    fn uses(&self, stems: &[String]) -> bool {
        self.words.iter().any(|w| same_word(w, stems))
    }
}

/// Where in a clause a word is, for what it may say about the clause.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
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
struct Clause {
    text: String,
    tokens: Vec<Token>,
    places: Vec<Place>,
    intent: Intent,
    /// Focus items as text (for the next clause's pronouns and for declining).
    items: Vec<String>,
    /// Whether the focus is the clause's own (not a pronoun's antecedent).
    own_focus: bool,
    /// The head words of its own focus items.
    heads: Vec<Vec<String>>,
    /// Word forms of the verb after its subject ("should I *add* anything").
    verb: Option<Vec<String>>,
    /// Whether the clause is a question word and at most a cue ("and how thick?").
    elliptical: bool,
    /// Where a placing verb puts its focus ("into the kitchen bin").
    destination: Option<Vec<String>>,
}

/// A sentence's clauses before analysis: text, and the antecedent a parenthesised question
/// refers to.
struct RawClause {
    text: String,
    antecedent: Option<String>,
    options: Option<String>,
    example: Option<String>,
}

fn normalise(question: &str) -> String {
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

fn starts_clause(words: &[&str]) -> bool {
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
fn split_sentence(sentence: &str) -> Vec<String> {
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
fn strip_lead(mut s: &str) -> &str {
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
enum Paren {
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

fn parenthesis_kind(p: &str) -> Paren {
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
fn last_phrase(text: &str) -> String {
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
fn raw_clauses(question: &str) -> Vec<RawClause> {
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
fn noun_phrases(tokens: &[Token], at: usize) -> Vec<(usize, usize)> {
    phrases_from(tokens, at, true)
}

/// `noun_phrases`, reading "a lot of X" as X only when `measures` (once: the X is read
/// without it, so that the reading stays linear).
fn phrases_from(tokens: &[Token], mut at: usize, measures: bool) -> Vec<(usize, usize)> {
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
fn at_word<'a>(words: &[&'a str], i: usize) -> &'a str {
    words.get(i).copied().unwrap_or_default()
}

/// The word at `i`, or "" past the end.
fn at(words: &[String], i: usize) -> &str {
    words.get(i).map_or("", String::as_str)
}

/// What a clause asks for, from its first words.
fn intent_of(words: &[String], colon: usize) -> Intent {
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
fn verb_after(words: &[String], s: usize) -> usize {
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
fn focus_of(tokens: &[Token], words: &[String], n: usize) -> Option<Vec<(usize, usize)>> {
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
    fn analyse(raw: &RawClause, topic: &Option<Vec<String>>) -> Clause {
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
    fn cue_text(&self) -> String {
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

fn strip_example(e: &str) -> String {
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
fn command_topic(command: &str) -> Option<Vec<String>> {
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

/// Answers questions from a scenario's facts and declines the rest.
#[derive(Debug, Clone)]
pub struct SimulatedPerson {
    facts: Vec<Known>,
    topic: Option<Vec<String>>,
    /// Word forms of the command: what an answer's "it" or "them" stands for ("Yes,
    /// peel them first" is about the carrots, not the cutting board).
    command_words: Vec<Vec<String>>,
    /// Word forms of all the task's things (the command's and every fact's): what "it"
    /// stands for in where to bring or put it ("Bring it to me" is where the mug goes).
    task_words: Vec<Vec<String>>,
}

/// The facts that answer each part of a question, and the parts none answers.
#[derive(Debug, Clone, Default)]
struct Answered {
    /// Fact indices, in the order the question asks about them.
    facts: Vec<usize>,
    /// What the person cannot say anything about ("the spatula"), each with the clause
    /// that asked it.
    declined: Vec<Declined>,
}

/// A part of a question no fact answered.
#[derive(Debug, Clone)]
struct Declined {
    /// The thing asked about ("the spatula").
    item: String,
    /// The clause that asked it, as asked.
    clause: String,
    /// Whether the clause is asked of what it names without an act of its own ("Which
    /// of them should I use?", "where is it?", or a clause another fact answered), so that
    /// a thing the answers are about is no part left open.
    settled_by_answers: bool,
}

/// Verbs that say nothing of what is asked ("should I do anything").
const GENERIC_VERBS: &[&str] = &[
    "do", "have", "get", "want", "like", "need", "know", "be", "make", "go", "say", "tell", "prefer", "mean",
];

/// Cues that any question may have, which alone say nothing of what it asks.
const GENERIC_CUES: &[&str] = &[
    "where", "what", "which", "how", "who", "when", "why", "location", "find", "kept", "stored", "use",
    "want", "like", "need", "add", "any", "also", "have", "prefer", "before", "after", "should", "do", "can",
    "time",
];

/// Acts a yes-or-no question may name without asking about the act itself ("Should I
/// use the kettle?" asks which kettle).
const PLAIN_ACTS: &[&str] = &["use", "add", "include", "serve", "prepare", "give"];
/// Cues that only mark a question as asking what to do ("should", "want").
const ASKING_CUES: &[&str] = &[
    "should", "want", "like", "need", "prefer", "any", "also", "do", "can", "add", "use", "after", "before",
    "when", "first",
];

/// Number words that count things ("two carrots"); "one" is left out, it is mostly a
/// pronoun ("one of the cupboards").
const COUNTS: &[&str] = &[
    "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve", "several",
    "dozen",
];

/// Words that measure rather than name a thing: "how many grams of fertiliser" is
/// declined as the whole question, not as "grams".
const MEASURES: &[&str] = &[
    "gram",
    "grams",
    "g",
    "kilogram",
    "kilograms",
    "kg",
    "litre",
    "litres",
    "liter",
    "liters",
    "millilitre",
    "millilitres",
    "milliliter",
    "milliliters",
    "ml",
    "cup",
    "cups",
    "spoon",
    "spoons",
    "teaspoon",
    "teaspoons",
    "tablespoon",
    "tablespoons",
    "minute",
    "minutes",
    "second",
    "seconds",
    "hour",
    "hours",
    "degree",
    "degrees",
    "piece",
    "pieces",
    "amount",
    "much",
    "many",
    "size",
    "temperature",
    "time",
];

impl SimulatedPerson {
    /// The person who knows these facts; `command` tells what a first pronoun refers to.
    pub fn new(command: &str, facts: &[Fact]) -> Self {
        let compile = |ps: &[String]| ps.iter().filter_map(|p| Matcher::new(p)).collect::<Vec<_>>();
        let plain = |c: &str| c.chars().all(|c| c.is_alphanumeric() || c == ' ');
        let words_of = |s: &str| {
            tokenize(&s.to_lowercase())
                .into_iter()
                .map(|t| t.stems)
                .collect::<Vec<_>>()
        };
        let facts: Vec<Known> = facts
            .iter()
            .map(|f| {
                // The answer read once, for everything the matching asks of it.
                let tokens = tokenize(&f.answer.to_lowercase());
                let answer_words: Vec<&str> = tokens.iter().map(|t| t.word.as_str()).collect();
                let answer_stems: Vec<Vec<String>> = tokens.iter().map(|t| t.stems.clone()).collect();
                let mut words = answer_stems.clone();
                for a in &f.about {
                    words.extend(words_of(a));
                }
                // "Bring it to me", "Yes, peel them first", "No need to sort them": the
                // answer's first act, and whether it is on a pronoun.
                let first = answer_words.iter().position(|w| {
                    w.chars().any(char::is_alphanumeric)
                        && !function_word(w)
                        && !is(DETS, w)
                        && !is(&["yes", "no", "need", "please"], w)
                });
                let pronoun_object = first
                    .and_then(|i| answer_words.get(i + 1))
                    .is_some_and(|o| is(&["it", "them"], o));
                // An act has an object after it ("peel them", "put the ...").
                let act = first
                    .filter(|&i| {
                        answer_words
                            .get(i + 1)
                            .is_some_and(|o| is(&["it", "them"], o) || is(DETS, o))
                    })
                    .map(|i| answer_stems[i].clone());
                let amount = has_amount(&answer_words);
                Known {
                    id: f.id.clone(),
                    about: compile(&f.about),
                    cues: compile(&f.cues),
                    form: answer_form(&answer_words),
                    amount,
                    only_amount: amount && f.answer.split_whitespace().count() <= 3,
                    duration: has_duration(&answer_words),
                    locates: answer_words.windows(2).any(|p| {
                        is(
                            &[
                                "from", "in", "on", "at", "under", "above", "below", "inside", "behind",
                                "beside", "next",
                            ],
                            p[0],
                        ) && (is(DETS, p[1]) || p[1] == "to")
                    }),
                    answer: f.answer.clone(),
                    act,
                    answer_stems,
                    words,
                    cue_words: f
                        .cues
                        .iter()
                        .filter(|c| plain(c))
                        .flat_map(|c| words_of(c))
                        .collect(),
                    pronoun_object,
                }
            })
            .collect();
        let command_words = words_of(command);
        let mut task_words = command_words.clone();
        for f in &facts {
            task_words.extend(f.words.iter().cloned());
        }
        SimulatedPerson {
            facts,
            topic: command_topic(command),
            command_words,
            task_words,
        }
    }

    /// Which facts answer which parts of a question.
    fn analyse(&self, question: &str) -> Answered {
        let mut out = Answered::default();
        let raw = raw_clauses(question);
        let mut topic = self.topic.clone();
        let mut any_clause = false;
        let mut before: Vec<usize> = Vec::new();
        let mut place: Option<Vec<String>> = None;
        for r in &raw {
            if r.text.trim().is_empty() {
                // A fragment that names what the next parenthesised question is about.
                if r.antecedent.is_some() {
                    topic = r.antecedent.clone().map(|a| vec![a]);
                }
                continue;
            }
            // "Should I throw the tea bag into the bin, and where is it?": after where a
            // thing goes, "where is it" asks about that place.
            let mut clause = Clause::analyse(r, &topic);
            // Only "it": "where are they" after "put glasses on the table" is the glasses.
            let singular = r.text.split(|c: char| !c.is_alphanumeric()).any(|w| w == "it");
            if let Some(d) = place.take().filter(|_| singular) {
                let there = Clause::analyse(r, &Some(d));
                if !clause.own_focus && there.intent == Intent::Location {
                    clause = there;
                }
            }
            any_clause = true;
            let (chosen, declined) = self.answer_clause(&clause, &before);
            let chosen_here = chosen.clone();
            for &f in &chosen {
                if !out.facts.contains(&f) {
                    out.facts.push(f);
                }
            }
            before = chosen;
            // The clause as asked, its "i" upper-case again (the analysis reads lower case).
            let asked = r
                .text
                .trim()
                .trim_end_matches(['?', '.', '!'])
                .trim()
                .split(' ')
                .map(|w| if w == "i" { "I" } else { w })
                .collect::<Vec<_>>()
                .join(" ");
            let plain_act = clause
                .verb
                .as_ref()
                .is_none_or(|v| v.iter().any(|f| is(GENERIC_VERBS, f) || is(PLAIN_ACTS, f)));
            let settled_by_answers = !chosen_here.is_empty() || !clause.own_focus || plain_act;
            out.declined.extend(declined.into_iter().map(|item| Declined {
                item,
                clause: asked.clone(),
                settled_by_answers,
            }));
            place = clause.destination.clone();
            if !clause.items.is_empty() || !clause.own_focus {
                topic = Some(clause.items.clone());
            }
        }
        if !any_clause {
            // Not a question the analysis understands at all: the catch-all facts of
            // benchmark rows still answer it.
            out.facts.extend(
                self.facts
                    .iter()
                    .enumerate()
                    .filter(|(_, f)| f.catch_all())
                    .map(|(i, _)| i),
            );
        }
        out
    }

    fn answer_clause(&self, clause: &Clause, before: &[usize]) -> (Vec<usize>, Vec<String>) {
        let cue_text = clause.cue_text();
        let cue_tokens = tokenize(&cue_text);
        let yes_no = clause.tokens.first().is_some_and(|t| is(AUX, &t.word));
        // The act a yes-or-no question asks about, when it is more than wanting, using or
        // putting ("Should I *warm* the milk?").
        let act = clause.verb.as_ref().filter(|v| {
            yes_no
                && !v
                    .iter()
                    .any(|f| is(GENERIC_VERBS, f) || is(PLACING, f) || is(PLAIN_ACTS, f))
        });
        // Which facts name each focus item's head, whatever their cues: an item named by
        // one fact ("a cleaning *spray*") is not another's for a word before its head.
        let mut head_named: Vec<Vec<usize>> = vec![Vec::new(); clause.items.len()];
        // (fact, best place, about length, cue length, about entries matched)
        let mut candidates: Vec<(usize, Place, usize, usize, usize)> = Vec::new();
        // Every focus item each fact names (item, at its head): "milk, sugar or honey"
        // are all one fact's.
        let mut focus_hits: Vec<Vec<(usize, bool)>> = vec![Vec::new(); self.facts.len()];
        // Facts asked about by a cued mention in passing ("on medium heat"), beside what
        // the focus asks.
        let mut extras: Vec<usize> = Vec::new();
        for (i, f) in self.facts.iter().enumerate() {
            if f.catch_all() {
                candidates.push((i, Place::Plain, 0, 0, 0));
                continue;
            }
            let mut best: Option<(Place, usize)> = None;
            let mut matched = 0;
            let mut mentioned = false;
            for a in &f.about {
                let mut hit = false;
                for (s, e) in a.find(&clause.text, &clause.tokens) {
                    // "the cutting board", "the frying pan": the -ing word names the
                    // thing, not the act ("cut", "fry").
                    let modifier = s == e
                        && matches!(clause.places[s], Place::Focus(_, false))
                        && clause.tokens[s].word.ends_with("ing")
                        && !a.is_exact(&clause.tokens[s].word);
                    // "throw the peel" is not "Yes, peel them first": the answer's act
                    // named as a thing.
                    let act_as_thing = s == e
                        && f.form == AnswerForm::YesNo
                        && s > 0
                        && is(DETS, &clause.tokens[s - 1].word)
                        && f.act
                            .as_ref()
                            .is_some_and(|v| same_word(v, &clause.tokens[s].stems));
                    if modifier || act_as_thing {
                        continue;
                    }
                    let place = (s..=e)
                        .map(|k| clause.places[k])
                        .min_by_key(|p| rank(*p))
                        .unwrap_or(Place::Plain);
                    // "on medium heat", "in small pieces": a thing mentioned in passing
                    // with a cue of its own fact before it is asked about too.
                    let cued = place == Place::Passing
                        && s > 0
                        && f.cue_words.iter().any(|c| same_word(c, &clause.tokens[s - 1].stems))
                        && f.cues.iter().any(|c| matches!(c, Matcher::Words(w, _) if w.len() == 1 && same_word(&w[0], &clause.tokens[s - 1].stems)));
                    if cued {
                        mentioned = true;
                    }
                    if place == Place::Passing && !a.is_phrase_word() && !a.is_any() && !cued {
                        continue;
                    }
                    // Every item the match spans ("put the cloth and the spray back").
                    for p in &clause.places[s..=e] {
                        if let Place::Focus(k, head) = *p {
                            if head && !head_named[k].contains(&i) {
                                head_named[k].push(i);
                            }
                            if !focus_hits[i].contains(&(k, head)) {
                                focus_hits[i].push((k, head));
                            }
                        }
                    }
                    hit = true;
                    let place = if place == Place::Passing {
                        Place::Plain
                    } else {
                        place
                    };
                    let better = best.is_none_or(|(p, l)| {
                        (rank(place), std::cmp::Reverse(a.len())) < (rank(p), std::cmp::Reverse(l))
                    });
                    if better {
                        best = Some((place, a.len()));
                    }
                }
                matched += usize::from(hit);
            }
            let Some((place, about_len)) = best else { continue };
            let cues: Vec<&Matcher> = f
                .cues
                .iter()
                .filter(|c| !c.find(&cue_text, &cue_tokens).is_empty())
                .collect();
            // "Is the butter in the fridge?" is answered by "Butter only; it is in the
            // fridge." whatever the fact's cues: its answer says where the thing is.
            let locates_focus = clause.intent == Intent::Location
                && f.locates
                && matches!(place, Place::Focus(_, true))
                && clause
                    .heads
                    .iter()
                    .any(|h| f.answer_stems.iter().any(|a| same_word(a, h)));
            let Some(cue_len) = cues.iter().map(|c| c.len()).max().or(locates_focus.then_some(0)) else {
                continue;
            };
            if !fits(clause.intent, f) {
                continue;
            }
            // A fact named only by the verb or a time word ("put", "after") must be about
            // the clause's own focus: "Should I put butter in the pan?" is not about
            // serving the eggs on a plate.
            // The degree asked ("how *strong*") or a cue of its own that the verb is
            // ("how should I *arrange* ...") says the fact is asked whatever the focus.
            let degree_word = clause.intent == Intent::Degree
                && f.about
                    .iter()
                    .any(|a| a.find(&clause.text, &clause.tokens).iter().any(|&(s, _)| s == 1));
            let verb_cue = clause.verb.as_ref().is_some_and(|v| {
                !is(GENERIC_CUES, &v[0])
                    && f.cues
                        .iter()
                        .any(|c| matches!(c, Matcher::Words(w, _) if w.len() == 1 && same_word(&w[0], v)))
                    && f.uses(v)
            });
            if !matches!(place, Place::Focus(..) | Place::Options)
                && clause.own_focus
                && !clause.heads.is_empty()
                && !mentioned
                && !degree_word
                && !verb_cue
            {
                let agrees = clause.heads.iter().any(|h| {
                    // Where to bring "it" is about any of the task's things when the
                    // command's thing is in the clause outside its focus ("put the mug
                    // when the coffee is ready"), else about the command's thing only
                    // (not "the used tea bag").
                    let served = clause.tokens.iter().zip(&clause.places).any(|(t, p)| {
                        !matches!(p, Place::Focus(..))
                            && self.command_words.iter().any(|c| same_word(c, &t.stems))
                    });
                    let things = if f.form == AnswerForm::Placing && served {
                        &self.task_words
                    } else {
                        &self.command_words
                    };
                    // "What setting ...": the focus is the fact's own aspect, a cue of it.
                    f.uses(h)
                        || f.cue_words.iter().any(|c| same_word(c, h))
                        || (f.pronoun_object && things.iter().any(|t| same_word(t, h)))
                });
                if !agrees {
                    continue;
                }
            }
            // "Should I warm the milk?" asks about warming, which "A little milk, no
            // sugar" does not tell, though it is about the milk and "should" is its cue.
            if let Some(v) = act {
                let only_asking = cues
                    .iter()
                    .all(|c| matches!(c, Matcher::Words(w, _) if w.len() == 1 && is(ASKING_CUES, &w[0][0])));
                let knows = f.uses(v)
                    || f.cues
                        .iter()
                        .any(|c| matches!(c, Matcher::Words(w, _) if w.len() == 1 && same_word(&w[0], v)));
                // "No napkins needed." answers any act on napkins.
                let negates = f
                    .answer_stems
                    .first()
                    .is_some_and(|w| is(&["no", "nothing", "none"], &w[0]));
                if only_asking && !knows && !negates {
                    continue;
                }
            }
            if mentioned {
                extras.push(i);
            }
            candidates.push((i, place, about_len, cue_len, matched));
        }

        // "Should I take the tea bag out?" is answered by "..., then take the bag out": an
        // answer that does that very act to that very thing.
        // Its things: the focus's heads, or what a pronoun stands for ("take it out").
        let things: Vec<Vec<String>> = if clause.own_focus {
            clause.heads.clone()
        } else {
            clause
                .items
                .iter()
                .filter_map(|item| tokenize(item).pop().map(|t| t.stems))
                .collect()
        };
        if candidates.is_empty()
            && yes_no
            && let Some(v) = clause
                .verb
                .as_ref()
                .filter(|v| !v.iter().any(|f| is(GENERIC_VERBS, f) || is(PLAIN_ACTS, f)))
            && let Some(i) = self.the_one(|&i| {
                // The act as a verb, not "the cut carrots".
                let a = &self.facts[i].answer_stems;
                let acts = (0..a.len()).any(|j| {
                    same_word(&a[j], v) && !(j > 0 && a[j - 1].first().is_some_and(|w| is(DETS, w)))
                });
                acts && things.iter().any(|h| a.iter().any(|w| same_word(w, h)))
            })
        {
            candidates.push((i, Place::Plain, 0, 0, 0));
        }
        // "Is half a glass per pot enough?": a yes-or-no question that proposes what a
        // fact's answer says: two words of it or more (not verbs, not -ing words) beyond
        // what the fact is about, the most of any fact; unless it asks where to put a
        // thing or about an act the answer does not name.
        let placing = clause
            .verb
            .as_ref()
            .is_some_and(|v| v.iter().any(|f| is(PLACING, f)))
            && !clause.tokens.iter().any(|t| t.word == "from");
        if candidates.is_empty() && yes_no && !placing {
            let own: Vec<&Token> = clause
                .tokens
                .iter()
                .take_while(|t| t.word != "|")
                .filter(|t| {
                    let w = t.word.as_str();
                    !t.punct
                        && !function_word(w)
                        && !is(DETS, w)
                        && !is(PRONOUNS, w)
                        && !is(VERBS, w)
                        && !is(PLACING, w)
                        && !is(GENERIC_VERBS, w)
                        && !w.ends_with("ing")
                        && !t.stems.iter().any(|s| is(VERBS, s) || is(PLAIN_ACTS, s))
                })
                .collect();
            // Distinct shared words; none unless there are two and one is beyond `about`.
            let overlap = |f: &Known| {
                let mut shared: Vec<(&str, bool)> = own
                    .iter()
                    .filter(|t| f.answer_stems.iter().any(|a| same_word(a, &t.stems)))
                    .map(|t| {
                        let about = f
                            .about
                            .iter()
                            .any(|a| !a.find(&t.word, &tokenize(&t.word)).is_empty());
                        (t.stems.last().map_or(t.word.as_str(), String::as_str), about)
                    })
                    .collect();
                shared.sort_unstable();
                shared.dedup_by(|a, b| a.0 == b.0);
                let beyond = shared.iter().any(|(_, about)| !about);
                if shared.len() >= 2 && beyond {
                    shared.len()
                } else {
                    0
                }
            };
            let counts: Vec<usize> = self.facts.iter().map(overlap).collect();
            let top = counts.iter().copied().max().unwrap_or(0);
            if top >= 1 && counts.iter().filter(|&&c| c == top).count() == 1 {
                let i = counts.iter().position(|&c| c == top).unwrap_or_default();
                let acts = act.is_none_or(|v| self.facts[i].uses(v));
                if acts {
                    candidates.push((i, Place::Plain, 0, 0, 0));
                }
            }
        }
        // "Should I use a paring knife?": which knife to use, which the fact whose answer
        // says what to use about it tells.
        let using = yes_no && clause.verb.as_ref().is_some_and(|v| v[0] == "use");
        if candidates.is_empty()
            && using
            && let Some(i) = self.the_one(|&i| {
                self.facts[i].form == AnswerForm::Use && focus_hits[i].iter().any(|&(_, head)| head)
            })
        {
            candidates.push((i, Place::Plain, 0, 0, 0));
        }
        // "What heat should I use?": the one fact about the heat whose answer names it
        // ("Medium heat."), when no cue says more.
        let which = clause
            .tokens
            .first()
            .is_some_and(|t| is(&["what", "which"], &t.word));
        if candidates.is_empty()
            && which
            && clause.intent == Intent::Other
            && let Some(i) = self.the_one(|&i| {
                    let f = &self.facts[i];
                    focus_hits[i].iter().any(|&(_, head)| head)
                        && matches!(f.form, AnswerForm::Other | AnswerForm::Use)
                        && !f.only_amount
                        // Named as a thing, not as a modifier ("capsule machine").
                        && things.iter().any(|h| {
                            (0..f.answer_stems.len()).any(|j| {
                                same_word(&f.answer_stems[j], h)
                                    && f.answer_stems.get(j + 1).is_none_or(|n| n.is_empty() || function_word(&n[0]))
                            })
                        })
                })
        {
            candidates.push((i, Place::Plain, 0, 0, 0));
        }
        // "Where are you sitting?": where MASTER is, which only an answer that brings
        // something "to me" somewhere tells.
        let word = |i: usize| clause.tokens.get(i).map_or("", |t| t.word.as_str());
        let asks_where_you_are = clause.intent == Intent::Location
            && is(&["are", "will", "would"], word(1))
            && word(2) == "you"
            && (is(
                &["", "be", "sitting", "seated", "now", "right", "located"],
                word(3),
            ) || (!clause.own_focus && matches!(clause.places.get(3), Some(Place::Focus(..)))));
        if asks_where_you_are {
            let to_me = self.facts.iter().position(|f| {
                f.locates
                    && f.answer_stems.windows(2).any(|p| {
                        p[0].first().is_some_and(|w| w == "to") && p[1].first().is_some_and(|w| w == "me")
                    })
            });
            return (to_me.into_iter().collect(), Vec::new());
        }
        // "..., and if so how much?": a clause of a question word alone asks about what
        // the clause before it was answered with, when that fits.
        if clause.elliptical && !before.is_empty() {
            // A bare "where?" after "Shall I bring it to you" asks where it goes.
            let fitting: Vec<usize> = before
                .iter()
                .copied()
                .filter(|&i| {
                    fits(clause.intent, &self.facts[i])
                        || (clause.intent == Intent::Location && fits(Intent::Destination, &self.facts[i]))
                })
                .collect();
            if !fitting.is_empty() && self.by_own_cue(clause).is_none_or(|i| before.contains(&i)) {
                return (fitting, Vec::new());
            }
        }
        // "Should I add anything?": nothing named, so the fact whose cue is the very verb
        // asked with ("add"), when only one fact has it.
        // "How do you take your coffee?" names only the command's thing: the same.
        let only_ours = clause.own_focus
            && !clause.heads.is_empty()
            && clause.heads.iter().all(|h| {
                self.topic
                    .iter()
                    .flatten()
                    .any(|t| tokenize(t).last().is_some_and(|l| same_word(&l.stems, h)))
            });
        let indefinite = clause.own_focus && !clause.items.is_empty() && clause.heads.is_empty();
        if candidates.is_empty() && (indefinite || only_ours) {
            if let Some(v) = clause
                .verb
                .as_ref()
                .filter(|v| indefinite && !is(GENERIC_VERBS, &v[0]))
                && let Some(i) = self.the_one(|&i| {
                    self.facts[i]
                        .cues
                        .iter()
                        .any(|c| matches!(c, Matcher::Words(w, _) if w.len() == 1 && same_word(&w[0], v)))
                })
            {
                candidates.push((i, Place::Plain, 0, 0, 0));
            }
            // "Would you like anything on the toast?": the one fact that most of the
            // clause's cues ask for, two at least, when the clause names nothing but the
            // task's things ("anything with the eggs, such as toast" is not seasoning).
            let names_other = clause.tokens.iter().zip(&clause.places).any(|(t, p)| {
                !t.punct
                    && !matches!(p, Place::Focus(..))
                    && !function_word(&t.word)
                    && !is(DETS, &t.word)
                    && !is(VERBS, &t.word)
                    && !is(GENERIC_VERBS, &t.word)
                    && !is(&["would", "else", "such", "example"], &t.word)
                    && !self.command_words.iter().any(|c| same_word(c, &t.stems))
            });
            if candidates.is_empty() && !names_other {
                let counts: Vec<usize> = self
                    .facts
                    .iter()
                    .map(|f| {
                        f.cues
                            .iter()
                            .filter(|c| !c.find(&cue_text, &cue_tokens).is_empty())
                            .count()
                    })
                    .collect();
                let top = counts.iter().copied().max().unwrap_or(0);
                if top >= 2 && counts.iter().filter(|&&c| c == top).count() == 1 {
                    let i = counts.iter().position(|&c| c == top).unwrap_or_default();
                    if fits(clause.intent, &self.facts[i]) {
                        candidates.push((i, Place::Plain, 0, 0, 0));
                    }
                }
            }
        }
        // "How hot should the pan be?": a degree or a time of the thing, which the fact
        // with that cue tells.
        let degree = matches!(clause.intent, Intent::Degree | Intent::Duration);
        if candidates.is_empty()
            && (!clause.own_focus || degree)
            && let Some(i) = self.by_own_cue(clause)
        {
            candidates.push((i, Place::Plain, 0, 0, 0));
        }
        let mut chosen = Vec::new();
        let mut declined = Vec::new();
        for (k, item) in clause.items.iter().enumerate() {
            let best = candidates
                .iter()
                .filter_map(|&(i, _, a, c, _)| {
                    let head = focus_hits[i].contains(&(k, true));
                    // A word before the head of an item another fact names by its head
                    // ("a cleaning spray") does not make the item this fact's.
                    // ... unless its answer names the head too ("fill the water bowl").
                    let head_in_answer = clause.tokens.iter().zip(&clause.places).any(|(t, p)| {
                        *p == Place::Focus(k, true)
                            && self.facts[i].answer_stems.iter().any(|a| same_word(a, &t.stems))
                    });
                    let before_head = focus_hits[i].contains(&(k, false))
                        && (head_in_answer || !head_named[k].iter().any(|&j| j != i));
                    (head || before_head).then_some((head, a, c, std::cmp::Reverse(i), i))
                })
                .max();
            match best {
                Some((.., i)) => {
                    if !chosen.contains(&i) {
                        chosen.push(i);
                    }
                    // "a dark roast capsule": the fact its modifier names asks too, when that
                    // fact's answer names the thing ("A dark roast capsule.").
                    for &(j, ..) in &candidates {
                        // The answer says the item as the question does: modifier, then head.
                        let said = |f: &Known| {
                            let item: Vec<&Token> = clause
                                .tokens
                                .iter()
                                .zip(&clause.places)
                                .filter(|(_, p)| matches!(p, Place::Focus(x, _) if *x == k))
                                .map(|(t, _)| t)
                                .collect();
                            item.windows(2).any(|m| {
                                f.answer_stems
                                    .windows(2)
                                    .any(|a| same_word(&a[0], &m[0].stems) && same_word(&a[1], &m[1].stems))
                            })
                        };
                        // Or the modifier is a cue of a fact about the head ("the *green* tea").
                        let cue_modifier = focus_hits[j].contains(&(k, true))
                            && clause.tokens.iter().zip(&clause.places).any(|(t, p)| {
                                *p == Place::Focus(k, false)
                                    && !is(GENERIC_CUES, &t.word)
                                    && self.facts[j].cue_words.iter().any(|c| same_word(c, &t.stems))
                            });
                        let modifier_named = j != i
                            && ((focus_hits[j].contains(&(k, false)) && said(&self.facts[j]))
                                || cue_modifier);
                        if modifier_named && !chosen.contains(&j) {
                            chosen.push(j);
                        }
                    }
                }
                None => declined.push(item.clone()),
            }
        }
        // "Would you like your tea plain, or with milk, sugar or lemon?": the offered
        // options are asked too.
        if !chosen.is_empty() {
            for &(i, p, ..) in &candidates {
                if p == Place::Options && !chosen.contains(&i) {
                    chosen.push(i);
                }
            }
        }
        if chosen.is_empty() {
            declined.clear();
            let best = candidates
                .iter()
                .filter(|&&(i, p, ..)| match p {
                    Place::Focus(k, false) => !head_named[k].iter().any(|&j| j != i),
                    _ => true,
                })
                .map(|&(i, p, a, c, n)| (std::cmp::Reverse(rank(p)), n, a + c, std::cmp::Reverse(i), i))
                .max();
            match best {
                Some((.., i)) => chosen.push(i),
                None => declined.push(clause.items.join(" and ")),
            }
        }
        // A clause that asks where something goes, answered by no fact's words: the fact
        // that says where the thing goes, if its answer names the thing.
        // "Should I leave the coffee on the counter?": where it goes, asked as yes or no.
        let placed_yes_no = yes_no
            && clause
                .verb
                .as_ref()
                .is_some_and(|v| v.iter().any(|f| is(PLACING, f)))
            && clause
                .tokens
                .iter()
                .any(|t| is(&["in", "on", "into", "onto", "at"], &t.word));
        if chosen.is_empty() && (clause.intent == Intent::Destination || placed_yes_no) {
            // Not an -ing word before the head: "the cutting board" is not named by "the
            // cut carrots".
            let words: Vec<Vec<String>> = clause
                .items
                .iter()
                .flat_map(|item| {
                    let tokens = tokenize(item);
                    let last = tokens.len().saturating_sub(1);
                    tokens
                        .into_iter()
                        .enumerate()
                        .filter(move |(j, t)| {
                            !t.word.contains('-')
                                && !is(DETS, &t.word)
                                && (*j == last || !t.word.ends_with("ing"))
                        })
                        .map(|(_, t)| t.stems)
                })
                .collect();
            // "A dark roast capsule" names the capsule but says nothing of where it goes.
            if let Some(i) = self.facts.iter().position(|f| {
                (f.form == AnswerForm::Placing || (f.form == AnswerForm::Other && f.locates))
                    && !f.only_amount
                    && f.answer_stems
                        .iter()
                        .any(|a| words.iter().any(|w| same_word(w, a)))
            }) {
                chosen.push(i);
                declined.clear();
            } else {
                // "Should I leave the coffee on the counter?": where the command's thing
                // goes is what the one answer that brings or puts "it" says.
                let ours = clause
                    .heads
                    .iter()
                    .any(|h| self.command_words.iter().any(|c| same_word(c, h)));
                let bringing: Vec<usize> = (0..self.facts.len())
                    .filter(|&i| self.facts[i].form == AnswerForm::Placing && self.facts[i].pronoun_object)
                    .collect();
                if let ([i], true) = (&bringing[..], ours) {
                    chosen.push(*i);
                    declined.clear();
                }
            }
        }
        for i in extras {
            if !chosen.contains(&i) {
                chosen.push(i);
            }
        }
        declined.retain(|d| !d.trim().is_empty());
        (chosen, declined)
    }

    /// The one fact (by index) that `pred` holds for, when there is exactly one.
    fn the_one(&self, pred: impl Fn(&usize) -> bool) -> Option<usize> {
        let mut hits = (0..self.facts.len()).filter(|i| pred(i));
        let first = hits.next()?;
        hits.next().is_none().then_some(first)
    }

    /// "..., and how thick?": the one fact whose distinctive cue (not a question word
    /// nor a generic verb) is among a clause's own words, when there is one.
    fn by_own_cue(&self, clause: &Clause) -> Option<usize> {
        let own: Vec<&Token> = clause
            .tokens
            .iter()
            .zip(&clause.places)
            .filter(|(t, p)| !t.punct && !matches!(p, Place::Focus(..)))
            .map(|(t, _)| t)
            .collect();
        self.the_one(|&i| {
            fits(clause.intent, &self.facts[i])
                && self.facts[i].cues.iter().any(|c| match c {
                    Matcher::Words(w, _) if w.len() == 1 && !is(GENERIC_CUES, &w[0][0]) => {
                        own.iter().any(|t| same_word(&t.stems, &w[0]))
                    }
                    // "how hot": a phrase with a word of its own, outside the focus.
                    Matcher::Words(w, _) if w.iter().any(|x| !is(GENERIC_CUES, &x[0]) && !is(AUX, &x[0])) => {
                        c.find(&clause.text, &clause.tokens)
                            .iter()
                            .any(|&(s, e)| (s..=e).all(|k| !matches!(clause.places[k], Place::Focus(..))))
                    }
                    _ => false,
                })
        })
    }

    /// The ids of the facts a question asks about, in the order it asks.
    pub fn facts_for(&self, question: &str) -> Vec<&str> {
        self.analyse(question)
            .facts
            .iter()
            .map(|&i| self.facts[i].id.as_str())
            .collect()
    }

    /// The answer to one question: each asked fact's answer, and a sentence declining
    /// the parts no fact covers; `None` (a refusal) when no fact covers any part.
    pub fn answer_one(&self, question: &str) -> Option<String> {
        let a = self.analyse(question);
        if a.facts.is_empty() {
            return None;
        }
        let mut parts: Vec<String> = a.facts.iter().map(|&i| self.facts[i].answer.clone()).collect();
        // What the answers are about: their words, their facts' `about` and cue words and
        // the command's. A part of a settled clause named there is answered ("Nothing
        // added." answers "milk, sugar, honey or lemon", "Medium heat." "high, medium or
        // low"), and so is "anything else". Elsewhere such a part, or a measure alone
        // ("grams"), is declined as what it asked, never as a thing just answered about
        // ("The watering can is under the sink. I don't know about the watering can.").
        let covered: Vec<&Vec<String>> = a
            .facts
            .iter()
            .flat_map(|&i| self.facts[i].words.iter().chain(self.facts[i].cue_words.iter()))
            .chain(self.command_words.iter())
            .collect();
        let (mut items, mut asked): (Vec<String>, Vec<String>) = (Vec::new(), Vec::new());
        for Declined {
            item,
            clause,
            settled_by_answers,
        } in &a.declined
        {
            let words: Vec<Token> = tokenize(item)
                .into_iter()
                .filter(|t| !t.punct && !is(DETS, &t.word))
                .collect();
            let vague = words.iter().all(|t| {
                is(INDEFINITE, &t.word)
                    || is(QUANTITIES, &t.word)
                    || is(NUMBER_WORDS, &t.word)
                    || is(&["else", "more", "elsewhere"], &t.word)
            });
            let covers = words
                .iter()
                .any(|t| covered.iter().any(|s| same_word(s, &t.stems)));
            if *settled_by_answers && (vague || covers) {
                continue;
            }
            let named = covers;
            let measure = !words.is_empty() && words.iter().all(|t| is(MEASURES, &t.word));
            if named || measure {
                if !asked.contains(clause) {
                    asked.push(clause.clone());
                }
            } else if !items.contains(item) {
                items.push(item.clone());
            }
        }
        if !items.is_empty() {
            parts.push(format!(
                "I don't know about {}; please decide yourself.",
                items.join(", ")
            ));
        }
        for clause in asked {
            parts.push(format!(
                "As for \"{clause}\": I don't know; please decide yourself."
            ));
        }
        Some(parts.join(" "))
    }
}

fn rank(p: Place) -> u8 {
    match p {
        Place::Focus(_, true) => 0,
        Place::Focus(_, false) => 1,
        Place::Options => 2,
        Place::Plain => 3,
        Place::Passing => 4,
    }
}

impl Person for SimulatedPerson {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        let answers = ask.questions.iter().map(|q| self.answer_one(&q.text)).collect();
        Box::pin(async move { answers })
    }
}
