//! Which facts answer a clause: the facts whose words the clause names (matched by
//! where the words stand in it), else the first of the fallback rules that finds one;
//! then which of them answers each focus item, and what is left declined.

use super::clauses::{Clause, Intent, Place};
use super::known::{AnswerForm, Known, fits};
use super::words::*;

/// What the person knows, read for answering.
#[derive(Debug, Clone)]
pub(super) struct Knowledge {
    /// The facts.
    pub(super) facts: Vec<Known>,
    /// What the command is about (the first pronoun's antecedent).
    pub(super) topic: Option<Vec<String>>,
    /// Word forms of the command: what an answer's "it" or "them" stands for ("Yes,
    /// peel them first" is about the carrots, not the cutting board).
    pub(super) command_words: Vec<Vec<String>>,
    /// Word forms of all the task's things (the command's and every fact's): what "it"
    /// stands for in where to bring or put it ("Bring it to me" is where the mug goes).
    pub(super) task_words: Vec<Vec<String>>,
    /// The fallback rules this person tries, in order (`FALLBACKS`).
    pub(super) fallbacks: Vec<(&'static str, Fallback)>,
}

/// A fact that may answer a clause: (fact, best place, about length, cue length, about
/// entries matched).
type Candidate = (usize, Place, usize, usize, usize);

/// A clause being answered, with what the rules read of it.
pub(super) struct Asked<'a> {
    clause: &'a Clause,
    cue_text: String,
    cue_tokens: Vec<Token>,
    /// Whether it is a yes-or-no question.
    yes_no: bool,
    /// The act a yes-or-no question asks about, when it is more than wanting, using or
    /// putting ("Should I *warm* the milk?").
    act: Option<&'a Vec<String>>,
    /// Its things: the focus's heads, or what a pronoun stands for ("take it out").
    things: Vec<Vec<String>>,
}

impl<'a> Asked<'a> {
    fn new(clause: &'a Clause) -> Self {
        let cue_text = clause.cue_text();
        let yes_no = clause.tokens.first().is_some_and(|t| is(AUX, &t.word));
        Asked {
            cue_tokens: tokenize(&cue_text),
            cue_text,
            yes_no,
            act: clause.verb.as_ref().filter(|v| {
                yes_no
                    && !v
                        .iter()
                        .any(|f| is(GENERIC_VERBS, f) || is(PLACING, f) || is(PLAIN_ACTS, f))
            }),
            things: if clause.own_focus {
                clause.heads.clone()
            } else {
                clause
                    .items
                    .iter()
                    .filter_map(|item| tokenize(item).pop().map(|t| t.stems))
                    .collect()
            },
            clause,
        }
    }
}

/// What the facts' words match in a clause.
pub(super) struct Matched {
    candidates: Vec<Candidate>,
    /// Which facts name each focus item's head, whatever their cues: an item named by
    /// one fact ("a cleaning *spray*") is not another's for a word before its head.
    head_named: Vec<Vec<usize>>,
    /// Every focus item each fact names (item, at its head): "milk, sugar or honey" are
    /// all one fact's.
    focus_hits: Vec<Vec<(usize, bool)>>,
    /// Facts asked about by a cued mention in passing ("on medium heat"), beside what the
    /// focus asks.
    extras: Vec<usize>,
}

/// A fallback rule: the fact it finds for a clause no fact's words answer.
pub(super) type Fallback = fn(&Knowledge, &Asked, &Matched) -> Option<usize>;

/// The fallback rules, tried in order when no fact's words answer a clause; the first
/// that finds a fact answers it. Each says why in its doc comment.
pub(super) const FALLBACKS: &[(&str, Fallback)] = &[
    ("the-act-asked", Knowledge::the_act_asked),
    ("proposed-answer", Knowledge::proposed_answer),
    ("what-to-use", Knowledge::what_to_use),
    ("which-thing", Knowledge::which_thing),
    ("most-cues", Knowledge::most_cues),
    ("own-cue", Knowledge::own_cue),
];

/// How well a place in the clause names a fact (lower is better).
pub(super) fn rank(p: Place) -> u8 {
    match p {
        Place::Focus(_, true) => 0,
        Place::Focus(_, false) => 1,
        Place::Options => 2,
        Place::Plain => 3,
        Place::Passing => 4,
    }
}

impl Knowledge {
    /// The facts that answer a clause (`before`: those that answered the clause before
    /// it), and the focus items none answers.
    pub(super) fn answer_clause(&self, clause: &Clause, before: &[usize]) -> (Vec<usize>, Vec<String>) {
        if let Some(whole) = self.whole_clause(clause, before) {
            return (whole, Vec::new());
        }
        let asked = Asked::new(clause);
        let mut m = self.matched(&asked);
        if m.candidates.is_empty()
            && let Some(i) = self.fallbacks.iter().find_map(|(_, rule)| rule(self, &asked, &m))
        {
            m.candidates.push((i, Place::Plain, 0, 0, 0));
        }
        let (mut chosen, mut declined) = self.per_item(clause, &m);
        self.options_or_best(clause, &m, &mut chosen, &mut declined);
        self.destination(&asked, &mut chosen, &mut declined);
        for &i in &m.extras {
            if !chosen.contains(&i) {
                chosen.push(i);
            }
        }
        declined.retain(|d| !d.trim().is_empty());
        (chosen, declined)
    }

    /// The clauses answered whole, whatever their words match: "Where are you sitting?"
    /// (where MASTER is, which only an answer that brings something "to me" somewhere
    /// tells) and "..., and if so how much?" (a clause of a question word alone asks about
    /// what the clause before it was answered with, when that fits).
    fn whole_clause(&self, clause: &Clause, before: &[usize]) -> Option<Vec<usize>> {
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
            return Some(to_me.into_iter().collect());
        }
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
                return Some(fitting);
            }
        }
        None
    }

    /// The facts whose `about` words the clause names, and where.
    fn matched(&self, asked: &Asked) -> Matched {
        let clause = asked.clause;
        let mut m = Matched {
            candidates: Vec::new(),
            head_named: vec![Vec::new(); clause.items.len()],
            focus_hits: vec![Vec::new(); self.facts.len()],
            extras: Vec::new(),
        };
        // Where to bring "it" is about any of the task's things when the command's thing is
        // in the clause outside its focus ("put the mug when the coffee is ready"), else
        // about the command's thing only (not "the used tea bag").
        let served = clause.tokens.iter().zip(&clause.places).any(|(t, p)| {
            !matches!(p, Place::Focus(..)) && self.command_words.iter().any(|c| same_word(c, &t.stems))
        });
        for (i, f) in self.facts.iter().enumerate() {
            self.match_fact(asked, served, i, f, &mut m);
        }
        m
    }

    /// Whether one fact answers the clause by its words, and how well.
    fn match_fact(&self, asked: &Asked, served: bool, i: usize, f: &Known, m: &mut Matched) {
        let (clause, cue_text, cue_tokens, act) =
            (asked.clause, &asked.cue_text, &asked.cue_tokens, asked.act);
        let Matched {
            candidates,
            head_named,
            focus_hits,
            extras,
        } = m;
        if f.catch_all() {
            candidates.push((i, Place::Plain, 0, 0, 0));
            return;
        }
        let AboutHits {
            best,
            matched,
            mentioned,
            second_word,
        } = about_hits(clause, i, f, head_named, focus_hits);
        let Some((place, about_len)) = best else { return };
        let cues: Vec<&Matcher> = f
            .cues
            .iter()
            .filter(|c| !c.find(cue_text, cue_tokens).is_empty())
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
            return;
        };
        if !fits(clause.intent, f) {
            return;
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
                return;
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
                return;
            }
        }
        if mentioned {
            extras.push(i);
        }
        candidates.push((i, place, about_len, cue_len, matched));
    }

    /// Which candidate answers each focus item (the others' items are declined).
    fn per_item(&self, clause: &Clause, m: &Matched) -> (Vec<usize>, Vec<String>) {
        let Matched {
            candidates,
            head_named,
            focus_hits,
            ..
        } = m;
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
                    for &(j, ..) in candidates.iter() {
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
        (chosen, declined)
    }

    /// The offered options asked too ("Would you like your tea plain, or with milk,
    /// sugar or lemon?"); with no item answered, the best candidate answers the clause.
    fn options_or_best(
        &self,
        clause: &Clause,
        m: &Matched,
        chosen: &mut Vec<usize>,
        declined: &mut Vec<String>,
    ) {
        let Matched {
            candidates,
            head_named,
            ..
        } = m;
        // "Would you like your tea plain, or with milk, sugar or lemon?": the offered
        // options are asked too.
        if !chosen.is_empty() {
            for &(i, p, ..) in candidates.iter() {
                // An offered option is asked as the clause asks: "one glass, or more?"
                // after "how much" asks an amount, not how the glass is served.
                if p == Place::Options && !chosen.contains(&i) && fits(clause.intent, &self.facts[i]) {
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
    }

    /// A clause that asks where something goes, answered by no fact's words (nothing
    /// chosen yet): the fact that says where the thing goes, if its answer names the thing.
    fn destination(&self, asked: &Asked, chosen: &mut Vec<usize>, declined: &mut Vec<String>) {
        let (clause, yes_no) = (asked.clause, asked.yes_no);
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
                (f.form == AnswerForm::Placing || (f.form == AnswerForm::Other && f.says_where_it_goes))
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
                // "Where do they go?" after "Put the books away.": where the command's
                // things go is the one answer that opens with a place.
                let ours = asked
                    .things
                    .iter()
                    .any(|h| self.command_words.iter().any(|c| same_word(c, h)));
                let bringing: Vec<usize> = (0..self.facts.len())
                    .filter(|&i| {
                        let f = &self.facts[i];
                        (f.form == AnswerForm::Placing && f.pronoun_object)
                            || (f.form == AnswerForm::Other && f.opens_with_place && !f.only_amount)
                    })
                    .collect();
                if let ([i], true) = (&bringing[..], ours) {
                    chosen.push(*i);
                    declined.clear();
                }
            }
        }
    }
}

/// Where a fact's `about` entries name things in a clause.
struct AboutHits {
    /// The best place an entry names (and that entry's length).
    best: Option<(Place, usize)>,
    /// How many entries name something.
    matched: usize,
    /// Whether a thing is mentioned in passing with a cue of the fact before it.
    mentioned: bool,
    /// Whether an entry names the clause's second word ("how *strong*").
    second_word: bool,
}

/// Reads where fact `i`'s `about` entries name things in the clause, and records the
/// focus items they name (`head_named`, `focus_hits`).
fn about_hits(
    clause: &Clause,
    i: usize,
    f: &Known,
    head_named: &mut [Vec<usize>],
    focus_hits: &mut [Vec<(usize, bool)>],
) -> AboutHits {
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
    AboutHits {
        best,
        matched,
        mentioned,
        second_word,
    }
}

/// The fallback rules (`FALLBACKS`).
impl Knowledge {
    /// "Should I take the tea bag out?" is answered by "..., then take the bag out": the
    /// one answer that does that very act (as a verb, not "the cut carrots") to that very
    /// thing.
    fn the_act_asked(&self, a: &Asked, _: &Matched) -> Option<usize> {
        let v = a
            .clause
            .verb
            .as_ref()
            .filter(|v| a.yes_no && !v.iter().any(|f| is(GENERIC_VERBS, f) || is(PLAIN_ACTS, f)))?;
        self.the_one(|&i| {
            let s = &self.facts[i].answer_stems;
            let acts = (0..s.len())
                .any(|j| same_word(&s[j], v) && !(j > 0 && s[j - 1].first().is_some_and(|w| is(DETS, w))));
            acts && a.things.iter().any(|h| s.iter().any(|w| same_word(w, h)))
        })
    }

    /// "Is half a glass per pot enough?": a yes-or-no question that proposes what a
    /// fact's answer says: two words of it or more (not verbs, not -ing words) beyond
    /// what the fact is about, the most of any fact; unless it asks where to put a thing
    /// or about an act the answer does not name.
    fn proposed_answer(&self, a: &Asked, _: &Matched) -> Option<usize> {
        let clause = a.clause;
        let placing = clause
            .verb
            .as_ref()
            .is_some_and(|v| v.iter().any(|f| is(PLACING, f)))
            && !clause.tokens.iter().any(|t| t.word == "from");
        if !a.yes_no || placing {
            return None;
        }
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
                .filter(|t| f.answer_stems.iter().any(|s| same_word(s, &t.stems)))
                .map(|t| {
                    let about = f
                        .about
                        .iter()
                        .any(|m| !m.find(&t.word, &tokenize(&t.word)).is_empty());
                    (t.stems.last().map_or(t.word.as_str(), String::as_str), about)
                })
                .collect();
            shared.sort_unstable();
            shared.dedup_by(|x, y| x.0 == y.0);
            let beyond = shared.iter().any(|(_, about)| !about);
            if shared.len() >= 2 && beyond {
                shared.len()
            } else {
                0
            }
        };
        let counts: Vec<usize> = self.facts.iter().map(overlap).collect();
        let top = counts.iter().copied().max().unwrap_or(0);
        if top == 0 || counts.iter().filter(|&&c| c == top).count() != 1 {
            return None;
        }
        let i = counts.iter().position(|&c| c == top).unwrap_or_default();
        a.act.is_none_or(|v| self.facts[i].uses(v)).then_some(i)
    }

    /// "Should I use a paring knife?": which knife to use, which the one fact whose
    /// answer says what to use about it tells.
    fn what_to_use(&self, a: &Asked, m: &Matched) -> Option<usize> {
        let using = a.yes_no && a.clause.verb.as_ref().is_some_and(|v| v[0] == "use");
        if !using {
            return None;
        }
        self.the_one(|&i| {
            self.facts[i].form == AnswerForm::Use && m.focus_hits[i].iter().any(|&(_, head)| head)
        })
    }

    /// "What heat should I use?": the one fact about the heat whose answer names it
    /// ("Medium heat."), as a thing, not as a modifier ("capsule machine"), when no cue
    /// says more.
    fn which_thing(&self, a: &Asked, m: &Matched) -> Option<usize> {
        let clause = a.clause;
        let which = clause
            .tokens
            .first()
            .is_some_and(|t| is(&["what", "which"], &t.word));
        if !which || clause.intent != Intent::Other {
            return None;
        }
        self.the_one(|&i| {
            let f = &self.facts[i];
            m.focus_hits[i].iter().any(|&(_, head)| head)
                && matches!(f.form, AnswerForm::Other | AnswerForm::Use)
                && !f.only_amount
                && a.things.iter().any(|h| {
                    (0..f.answer_stems.len()).any(|j| {
                        same_word(&f.answer_stems[j], h)
                            && f.answer_stems
                                .get(j + 1)
                                .is_none_or(|n| n.is_empty() || function_word(&n[0]))
                    })
                })
        })
    }

    /// Whether the clause names nothing of its own: an indefinite focus ("anything"),
    /// or only the command's things ("How do you take your coffee?").
    fn names_nothing_of_its_own(&self, clause: &Clause) -> bool {
        let only_ours = clause.own_focus
            && !clause.heads.is_empty()
            && clause.heads.iter().all(|h| {
                self.topic
                    .iter()
                    .flatten()
                    .any(|t| tokenize(t).last().is_some_and(|l| same_word(&l.stems, h)))
            });
        let indefinite = clause.own_focus && !clause.items.is_empty() && clause.heads.is_empty();
        indefinite || only_ours
    }

    /// "Would you like anything on the toast?": the one fact that most of the clause's
    /// cues ask for, two at least, when the clause names nothing but the task's things
    /// ("anything with the eggs, such as toast" is not seasoning).
    fn most_cues(&self, a: &Asked, _: &Matched) -> Option<usize> {
        let clause = a.clause;
        if !self.names_nothing_of_its_own(clause) {
            return None;
        }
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
        if names_other {
            return None;
        }
        let counts: Vec<usize> = self
            .facts
            .iter()
            .map(|f| {
                f.cues
                    .iter()
                    .filter(|c| !c.find(&a.cue_text, &a.cue_tokens).is_empty())
                    .count()
            })
            .collect();
        let top = counts.iter().copied().max().unwrap_or(0);
        if top < 2 || counts.iter().filter(|&&c| c == top).count() != 1 {
            return None;
        }
        let i = counts.iter().position(|&c| c == top).unwrap_or_default();
        fits(clause.intent, &self.facts[i]).then_some(i)
    }

    /// "How hot should the pan be?": a degree or a time of the thing, which the fact
    /// with that cue tells (and any clause whose focus is not its own).
    fn own_cue(&self, a: &Asked, _: &Matched) -> Option<usize> {
        let degree = matches!(a.clause.intent, Intent::Degree | Intent::Duration);
        if a.clause.own_focus && !degree {
            return None;
        }
        self.by_own_cue(a.clause)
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
}
