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

mod answer;
mod clauses;
mod glance;
mod known;
mod split;
mod words;

use crate::scenario::{Fact, Scenario};
use answer::Knowledge;
use clauses::*;
use known::*;
use rap_core::model::BoxFuture;
use rap_core::person::Person;
use rap_core::session::Ask;
use split::raw_clauses;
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
    known: Knowledge,
    /// Each fact's evidence patterns, in the facts' order (`None`: one that does not
    /// compile): what a choice of the model's must say to agree with the fact.
    evidence: Vec<Vec<Option<regex::Regex>>>,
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
        let evidence = facts
            .iter()
            .map(|f| {
                f.evidence
                    .iter()
                    .map(|p| crate::scenario::pattern(p).ok())
                    .collect()
            })
            .collect();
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
                let opens_with_place = answer_words
                    .iter()
                    .find(|w| w.chars().any(char::is_alphanumeric) && **w != "please")
                    .is_some_and(|w| {
                        is(
                            &[
                                "on", "in", "into", "onto", "at", "to", "under", "inside", "beside", "next",
                                "back", "behind", "above", "below",
                            ],
                            w,
                        )
                    });
                let locates = answer_words.windows(2).any(|p| {
                    is(
                        &[
                            "from", "in", "on", "at", "under", "above", "below", "inside", "behind",
                            "beside", "next",
                        ],
                        p[0],
                    ) && (is(DETS, p[1]) || p[1] == "to")
                });
                Known {
                    id: f.id.clone(),
                    about: compile(&f.about),
                    cues: compile(&f.cues),
                    form: answer_form(&answer_words),
                    amount,
                    only_amount: amount && f.answer.split_whitespace().count() <= 3,
                    duration: has_duration(&answer_words),
                    locates,
                    opens_with_place,
                    says_where_it_goes: opens_with_place
                        || (locates
                            && !answer_words.iter().any(|w| {
                                is(&["lying", "sitting", "standing", "kept", "stored", "located"], w)
                            })),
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
            evidence,
            known: Knowledge {
                facts,
                topic: command_topic(command),
                command_words,
                task_words,
                fallbacks: answer::FALLBACKS.to_vec(),
            },
        }
    }

    /// Which facts answer which parts of a question.
    fn analyse(&self, question: &str) -> Answered {
        let mut out = Answered::default();
        let raw = raw_clauses(question);
        let mut topic = self.known.topic.clone();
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
            let (chosen, declined) = self.known.answer_clause(&clause, &before);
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
                self.known
                    .facts
                    .iter()
                    .enumerate()
                    .filter(|(_, f)| f.catch_all())
                    .map(|(i, _)| i),
            );
        }
        out
    }

    /// Each fact's evidence patterns, compiled, in the facts' order (`None`: one that
    /// does not compile): what a plan or a choice must say to use the fact.
    pub(crate) fn evidence(&self) -> &[Vec<Option<regex::Regex>>] {
        &self.evidence
    }

    /// The ids of the facts a question asks about, in the order it asks.
    pub fn facts_for(&self, question: &str) -> Vec<&str> {
        self.analyse(question)
            .facts
            .iter()
            .map(|&i| self.known.facts[i].id.as_str())
            .collect()
    }

    /// The answer to one question: each asked fact's answer, and a sentence declining
    /// the parts no fact covers; `None` (a refusal) when no fact covers any part.
    pub fn answer_one(&self, question: &str) -> Option<String> {
        let a = self.analyse(question);
        if a.facts.is_empty() {
            return None;
        }
        let mut parts: Vec<String> = a
            .facts
            .iter()
            .map(|&i| self.known.facts[i].answer.clone())
            .collect();
        // What the answers are about: their words, their facts' `about` and cue words and
        // the command's. A part of a settled clause named there is answered ("Nothing
        // added." answers "milk, sugar, honey or lemon", "Medium heat." "high, medium or
        // low"), and so is "anything else". Elsewhere such a part, or a measure alone
        // ("grams"), is declined as what it asked, never as a thing just answered about
        // ("The watering can is under the sink. I don't know about the watering can.").
        let covered: Vec<&Vec<String>> = a
            .facts
            .iter()
            .flat_map(|&i| {
                self.known.facts[i]
                    .words
                    .iter()
                    .chain(self.known.facts[i].cue_words.iter())
            })
            .chain(self.known.command_words.iter())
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

impl Person for SimulatedPerson {
    fn answer<'a>(&'a mut self, ask: &'a Ask) -> BoxFuture<'a, Vec<Option<String>>> {
        let answers = ask
            .questions
            .iter()
            .map(|q| {
                if q.chosen.is_empty() {
                    self.answer_one(&q.text)
                } else {
                    self.glance(&q.chosen)
                }
            })
            .collect();
        Box::pin(async move { answers })
    }
}

#[cfg(test)]
mod tests {
    use crate::scenario::Scenario;
    use std::collections::BTreeMap;
    use std::path::PathBuf;

    /// Every fallback rule earns its place: with it left out, fewer questions of the
    /// labelled development set get exactly their facts.
    #[test]
    fn every_fallback_rule_answers_questions_the_others_do_not() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(dir.join("tests/person/questions.json")).unwrap();
        let set: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
        let mut scenarios: BTreeMap<String, Scenario> = BTreeMap::new();
        for q in &set {
            let name = q["scenario"].as_str().unwrap().to_string();
            scenarios.entry(name.clone()).or_insert_with(|| {
                let own = dir.join(format!("tests/person/{name}.toml"));
                let path = if own.exists() {
                    own
                } else {
                    dir.join(format!("../../../shared/scenarios/{name}.toml"))
                };
                Scenario::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
            });
        }
        let exact = |leave_out: Option<&str>| {
            set.iter()
                .filter(|q| {
                    let mut person = scenarios[q["scenario"].as_str().unwrap()].person();
                    person.known.fallbacks.retain(|(id, _)| Some(*id) != leave_out);
                    let mut given: Vec<&str> = person.facts_for(q["question"].as_str().unwrap());
                    let mut want: Vec<&str> = q["facts"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .filter_map(|f| f.as_str())
                        .collect();
                    given.sort_unstable();
                    want.sort_unstable();
                    given == want
                })
                .count()
        };
        let all = exact(None);
        for (id, _) in super::answer::FALLBACKS {
            let without = exact(Some(id));
            assert!(
                without < all,
                "without {id}: {without} exact, with every rule {all}"
            );
        }
    }
}
