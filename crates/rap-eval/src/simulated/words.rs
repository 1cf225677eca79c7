//! The words the simulated person reads a question with: word classes of its small
//! grammar, word forms, tokens, and how a fact's `about` and `cues` entries match.

use crate::scenario::pattern;
use regex::Regex;

// Word classes of the small grammar the analysis needs.
pub(super) const DETS: &[&str] = &[
    "the", "a", "an", "some", "any", "your", "my", "our", "his", "her", "its", "their", "each", "every",
    "all", "both", "only", "just", "another", "other", "more", "also", "two", "three", "four", "five",
];
pub(super) const PRONOUNS: &[&str] = &[
    "it", "they", "them", "one", "ones", "this", "that", "these", "those", "what", "which", "kind", "type",
    "sort",
];
/// Words that stand for something not yet named: a focus of their own, but no noun to
/// check a fact against.
pub(super) const INDEFINITE: &[&str] = &["anything", "something", "everything", "nothing", "any", "some"];
pub(super) const SUBJECTS: &[&str] = &["i", "we", "you", "me"];
pub(super) const WH: &[&str] = &[
    "where", "what", "which", "how", "who", "whom", "whose", "when", "why",
];
pub(super) const AUX: &[&str] = &[
    "is", "are", "was", "were", "be", "am", "do", "does", "did", "can", "could", "should", "shall", "would",
    "will", "may", "might", "must", "have", "has",
];
pub(super) const PREPS: &[&str] = &[
    "in", "on", "into", "onto", "from", "for", "with", "of", "at", "under", "above", "below", "behind",
    "beside", "between", "by", "near", "inside", "next", "without", "over", "through", "off", "across",
    "around", "out", "to", "instead",
];
/// Nouns of where a thing is ("which room", "what cupboard").
pub(super) const PLACE_NOUNS: &[&str] = &[
    "room", "cupboard", "drawer", "shelf", "cabinet", "place", "part", "fridge",
];
/// Prepositions that say where a thing is.
pub(super) const LOCATING: &[&str] = &[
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
pub(super) const MARKERS: &[&str] = &[
    "before", "after", "when", "while", "because", "until", "once", "than", "unless", "whether", "if", "so",
];
pub(super) const PLACING: &[&str] = &[
    "put", "place", "leave", "bring", "take", "throw", "serve", "hang", "carry", "move", "set", "deliver",
    "return", "go", "drop", "lay",
];
pub(super) const PARTICIPLES: &[&str] = &[
    "kept", "stored", "located", "found", "placed", "go", "goes", "belong", "belongs", "stay", "stays", "be",
    "sit", "sits", "lie", "lies", "hang", "hangs", "end", "live", "lives",
];
pub(super) const PARTICLES: &[&str] = &[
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
pub(super) const VERBS: &[&str] = &[
    "add", "leave", "put", "bring", "take", "use", "make", "cut", "cook", "serve", "stir", "beat", "wash",
    "peel", "wipe", "clean", "spray", "boil", "pour", "throw", "move", "place", "set", "get", "go", "keep",
    "dry", "heat", "fry", "season", "crack", "mix", "whisk", "stay", "fill", "rinse", "open", "close",
];
/// Verbs of wanting or needing, which end the noun phrase before them ("do the carrots
/// need peeling").
pub(super) const WANTING: &[&str] = &["need", "needs", "want", "wants", "require", "requires"];
/// Words that measure or classify what follows their "of" ("a lot of water", "what size
/// of eggs").
pub(super) const QUANTITIES: &[&str] = &[
    "lot", "lots", "bit", "couple", "pinch", "dash", "handful", "piece", "pieces", "slice", "slices",
    "spoonful", "amount", "number", "quantity", "kind", "kinds", "type", "types", "sort", "size", "variety",
    "brand", "drop", "splash",
];
pub(super) const NUMBER_WORDS: &[&str] = &[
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

pub(super) fn is(list: &[&str], w: &str) -> bool {
    list.contains(&w)
}

/// A word that ends a noun phrase: a preposition, an auxiliary, a question word, a
/// subject, a subordinate marker or a particle.
pub(super) fn function_word(w: &str) -> bool {
    [PREPS, AUX, WH, SUBJECTS, MARKERS, PARTICLES]
        .iter()
        .any(|list| is(list, w))
}

/// The forms a word may stand for: itself and what is left once an inflection is taken
/// off (plural, past, -ing), so that `carrot` matches "carrots" and `serve` "serving",
/// but `peel` does not match "peeler" nor `cup` "cupboard".
pub(super) fn stems(w: &str) -> Vec<String> {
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

/// Whether a word is a compound that ends in the entry ("bookshelf" ends in "shelf",
/// "tablespoon" in "spoon"): the entry at least four letters, before it at least three.
pub(super) fn compound(word: &str, entry: &[String]) -> bool {
    entry
        .iter()
        .any(|e| e.len() >= 4 && word.len() >= e.len() + 3 && word.ends_with(e.as_str()))
}

pub(super) fn same_word(a: &[String], b: &[String]) -> bool {
    a.iter().any(|x| b.contains(x))
}

/// One word of a clause, or a comma or colon (which the noun-phrase reader needs).
#[derive(Debug, Clone)]
pub(super) struct Token {
    pub(super) word: String,
    pub(super) stems: Vec<String>,
    pub(super) start: usize,
    pub(super) end: usize,
    pub(super) punct: bool,
}

pub(super) fn tokenize(text: &str) -> Vec<Token> {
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
pub(super) enum Matcher {
    /// A plain word or phrase: word forms in sequence.
    Words(Vec<Vec<String>>, bool),
    /// An entry with regex syntax, as the scenario format defines it.
    Regex(Regex),
    /// A regex that matches anything ("." in tasks made from benchmark rows).
    Any,
}

impl Matcher {
    pub(super) fn new(entry: &str) -> Option<Self> {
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
    pub(super) fn find(&self, text: &str, tokens: &[Token]) -> Vec<(usize, usize)> {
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
                    let single_compound = words.len() == 1 && compound(&tokens[start].word, &words[0]);
                    if tokens[start].punct || !(same_word(&tokens[start].stems, &words[0]) || single_compound)
                    {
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
    pub(super) fn is_exact(&self, word: &str) -> bool {
        matches!(self, Matcher::Words(w, _) if w.len() == 1 && w[0][0] == word)
    }

    pub(super) fn is_any(&self) -> bool {
        matches!(self, Matcher::Any)
    }

    /// Whether the entry starts with a preposition or a time word ("on the table",
    /// "after", "when done"): those name what a phrase is about, so they count even where
    /// a plain noun would only be mentioned in passing.
    pub(super) fn is_phrase_word(&self) -> bool {
        matches!(self, Matcher::Words(w, _) if w.first().is_some_and(|f| is(PREPS, &f[0]) || is(MARKERS, &f[0]) || f[0] == "afterwards"))
    }

    pub(super) fn len(&self) -> usize {
        match self {
            Matcher::Words(w, _) => w.len() * 4,
            Matcher::Regex(r) => r.as_str().len().min(12),
            Matcher::Any => 0,
        }
    }
}

/// Verbs that say nothing of what is asked ("should I do anything").
pub(super) const GENERIC_VERBS: &[&str] = &[
    "do", "have", "get", "want", "like", "need", "know", "be", "make", "go", "say", "tell", "prefer", "mean",
];

/// Cues that any question may have, which alone say nothing of what it asks.
pub(super) const GENERIC_CUES: &[&str] = &[
    "where", "what", "which", "how", "who", "when", "why", "location", "find", "kept", "stored", "use",
    "want", "like", "need", "add", "any", "also", "have", "prefer", "before", "after", "should", "do", "can",
    "time",
];

/// Acts a yes-or-no question may name without asking about the act itself ("Should I
/// use the kettle?" asks which kettle).
pub(super) const PLAIN_ACTS: &[&str] = &["use", "add", "include", "serve", "prepare", "give"];
/// Cues that only mark a question as asking what to do ("should", "want").
pub(super) const ASKING_CUES: &[&str] = &[
    "should", "want", "like", "need", "prefer", "any", "also", "do", "can", "add", "use", "after", "before",
    "when", "first",
];

/// Number words that count things ("two carrots"); "one" is left out, it is mostly a
/// pronoun ("one of the cupboards").
pub(super) const COUNTS: &[&str] = &[
    "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve", "several",
    "dozen",
];

/// Words that measure rather than name a thing: "how many grams of fertiliser" is
/// declined as the whole question, not as "grams".
pub(super) const MEASURES: &[&str] = &[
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
