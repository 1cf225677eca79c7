//! A fact as the person holds it: its compiled entries and what form its answer has.

use super::clauses::Intent;
use super::words::*;

/// What form an answer has, to check that it fits the intent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum AnswerForm {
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

pub(super) fn answer_form(words: &[&str]) -> AnswerForm {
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

pub(super) fn has_amount(words: &[&str]) -> bool {
    words
        .iter()
        .any(|w| w.chars().any(|c| c.is_ascii_digit()) || is(NUMBER_WORDS, w))
}

pub(super) fn has_duration(words: &[&str]) -> bool {
    words.iter().any(|w| {
        w.starts_with("minute")
            || w.starts_with("second")
            || w.starts_with("hour")
            || *w == "min"
            || *w == "until"
    })
}

/// Whether a fact's answer can answer a clause of this intent.
pub(super) fn fits(intent: Intent, f: &Known) -> bool {
    match intent {
        // "Yes, two glasses from the shelf above the sink" says where they are too.
        // A time says nothing of where a thing is or goes.
        _ if matches!(intent, Intent::Location | Intent::Destination) && f.duration => false,
        Intent::Location => match f.form {
            AnswerForm::YesNo => f.locates,
            AnswerForm::Placing | AnswerForm::Choice => false,
            _ => true,
        },
        // Where a thing goes is said by a placing act or a place ("On the second shelf",
        // "In a tall glass, brought to me"), not by naming the thing ("The four books
        // lying on the sofa").
        Intent::Destination => match f.form {
            AnswerForm::YesNo | AnswerForm::Where | AnswerForm::Use | AnswerForm::Choice => false,
            AnswerForm::Other => f.says_where_it_goes,
            AnswerForm::Placing => true,
        },
        Intent::Amount => f.amount,
        Intent::Duration => f.duration,
        Intent::Degree => matches!(f.form, AnswerForm::Other),
        Intent::Other => true,
    }
}

/// A fact ready for matching.
#[derive(Debug, Clone)]
pub(super) struct Known {
    pub(super) id: String,
    pub(super) about: Vec<Matcher>,
    pub(super) cues: Vec<Matcher>,
    pub(super) answer: String,
    pub(super) form: AnswerForm,
    /// Whether the answer gives an amount ("Two carrots.", "A pinch of salt").
    pub(super) amount: bool,
    /// Whether it is only an amount, in three words or fewer ("Two carrots.").
    pub(super) only_amount: bool,
    /// Whether it gives a duration ("for about 3 minutes").
    pub(super) duration: bool,
    /// Whether it says where something is ("from the shelf above the sink").
    pub(super) locates: bool,
    /// Whether it opens with a place ("On the second shelf ...", "In a tall glass ...").
    pub(super) opens_with_place: bool,
    /// Whether it can say where a thing goes: it opens with a place, or places things
    /// ("fork on the left, glass above the knife") without saying where one is now
    /// ("The four books lying on the sofa" names the books and where they lie).
    pub(super) says_where_it_goes: bool,
    /// Word forms of the answer.
    pub(super) answer_stems: Vec<Vec<String>>,
    /// Word forms of the answer's first content word: its act in "Yes, peel them first".
    pub(super) act: Option<Vec<String>>,
    /// Word forms the fact's answer and `about` entries use.
    pub(super) words: Vec<Vec<String>>,
    /// Word forms of its plain cues ("high", "medium", "low").
    pub(super) cue_words: Vec<Vec<String>>,
    /// Whether the answer's object is a pronoun ("Bring it to me"), so that it can be
    /// about any of the task's things.
    pub(super) pronoun_object: bool,
}

impl Known {
    pub(super) fn catch_all(&self) -> bool {
        self.about.iter().all(Matcher::is_any) && self.cues.iter().all(Matcher::is_any)
    }

    pub(super) fn uses(&self, stems: &[String]) -> bool {
        self.words.iter().any(|w| same_word(w, stems))
    }

    /// Whether one of its cues is this one word ("add", "medium").
    pub(super) fn cued_by(&self, stems: &[String]) -> bool {
        self.cues
            .iter()
            .any(|c| matches!(c, Matcher::Words(w, _) if w.len() == 1 && same_word(&w[0], stems)))
    }
}
