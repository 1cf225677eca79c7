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

mod clauses;
mod known;
mod words;

use crate::scenario::{Fact, Scenario};
use clauses::*;
use known::*;
use rap_core::model::BoxFuture;
use rap_core::person::Person;
use rap_core::session::Ask;
use words::*;

impl Scenario {
    /// The simulated person who knows this scenario's facts.
    pub fn person(&self) -> SimulatedPerson {
        SimulatedPerson::new(&self.command, &self.facts)
    }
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
            // (A clause's intent and whether its focus is its own do not depend on the
            // topic, so it is read again only when it would take the place.)
            if let Some(d) = place.take().filter(|_| singular)
                && !clause.own_focus
                && clause.intent == Intent::Location
            {
                clause = Clause::analyse(r, &Some(d));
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
        // Where to bring "it" is about any of the task's things when the command's thing is
        // in the clause outside its focus ("put the mug when the coffee is ready"), else
        // about the command's thing only (not "the used tea bag").
        let served = clause.tokens.iter().zip(&clause.places).any(|(t, p)| {
            !matches!(p, Place::Focus(..)) && self.command_words.iter().any(|c| same_word(c, &t.stems))
        });
        for (i, f) in self.facts.iter().enumerate() {
            if f.catch_all() {
                candidates.push((i, Place::Plain, 0, 0, 0));
                continue;
            }
            let mut best: Option<(Place, usize)> = None;
            let mut matched = 0;
            let mut mentioned = false;
            // Whether an entry names the clause's second word ("how *strong*").
            let mut second_word = false;
            for a in &f.about {
                let mut hit = false;
                for (s, e) in a.find(&clause.text, &clause.tokens) {
                    second_word |= s == 1;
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
                        && f.cue_words
                            .iter()
                            .any(|c| same_word(c, &clause.tokens[s - 1].stems))
                        && f.cued_by(&clause.tokens[s - 1].stems);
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
            let degree_word = clause.intent == Intent::Degree && second_word;
            let verb_cue = clause
                .verb
                .as_ref()
                .is_some_and(|v| !is(GENERIC_CUES, &v[0]) && f.cued_by(v) && f.uses(v));
            if !matches!(place, Place::Focus(..) | Place::Options)
                && clause.own_focus
                && !clause.heads.is_empty()
                && !mentioned
                && !degree_word
                && !verb_cue
            {
                let agrees = clause.heads.iter().any(|h| {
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
                let knows = f.uses(v) || f.cued_by(v);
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
                && let Some(i) = self.the_one(|&i| self.facts[i].cued_by(v))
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
