//! The person's glance at the model's own choices before the plan is final: what it
//! marked `ASSUMED` and its defaults for the questions it was not asked, shown once as
//! one numbered list the person may correct in one answer. Kept choices end the
//! session; a correction goes to the model for one more plan.

use super::*;
use crate::check::ActionKind;
use crate::reply::Chosen;

/// Most choices shown: a glance, not a questionnaire.
const MOST: usize = 8;

/// What the glance keeps across a session.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Glance {
    /// The questions of the current plan not asked, with the model's default for each:
    /// the model was not told of them yet, so its plan may not mark them.
    unasked: Vec<(String, String)>,
    /// Whether the choices were shown (once a session).
    shown: bool,
    /// Why the session ends once the person has glanced.
    finishing: Option<FinishReason>,
    /// Each glance, as the outcome reports it.
    pub(super) confirmations: Vec<Confirmation>,
}

impl Glance {
    /// A new plan: the questions of the one before were told to the model.
    pub(super) fn new_plan(&mut self) {
        self.unasked.clear();
    }

    /// A question of this plan not put to the person: its default is a choice.
    pub(super) fn unasked(&mut self, q: &Question) {
        if let Some(o) = q.otherwise.as_deref().filter(|o| !o.trim().is_empty()) {
            self.unasked.push((q.text.clone(), o.trim().to_string()));
        }
    }
}

impl Session {
    /// Ends the session, unless the person is first to glance at the model's choices.
    pub(super) fn finish_or_glance(&mut self, round: u32, reason: FinishReason, events: &mut Vec<Event>) {
        // No question reached the person: the repair that was to ride with the answers
        // goes now, alone.
        if let Some(problem) = self.repair_pending.take() {
            self.send_back(round, problem, events);
            self.state = State::NeedModel;
            return;
        }
        let items = match &self.last_plan {
            Some(plan) if self.cfg.confirm_defaults && !self.glance.shown => self.chosen(plan),
            _ => Vec::new(),
        };
        if items.is_empty() {
            events.push(self.finish(reason));
            return;
        }
        self.glance.shown = true;
        self.glance.finishing = Some(reason);
        let question = Question {
            id: format!("r{round}d1"),
            text: chosen_text(&items),
            reason: Some("the model's own choices, before the plan is final".into()),
            otherwise: Some("The plan stands as it is.".into()),
            chosen: items,
            ..Default::default()
        };
        events.push(Event::Asked {
            round,
            questions: vec![question.clone()],
        });
        self.state = State::NeedAnswers(Ask {
            round,
            plan: self.last_plan.clone().unwrap_or(Plan { steps: Vec::new() }),
            analysis: self.last_analysis.clone(),
            questions: vec![question],
        });
    }

    /// The choices of this plan: its `ASSUMED` values, then the defaults of questions
    /// not asked that the model has not heard of, at most [`MOST`].
    fn chosen(&self, plan: &Plan) -> Vec<Chosen> {
        let mut items: Vec<Chosen> = Vec::new();
        for (i, step) in plan.steps.iter().enumerate() {
            if let Some(v) = stated(step, "ASSUMED") {
                let what = [Some(step.action.as_str()), step.object.as_deref()]
                    .into_iter()
                    .flatten()
                    .collect::<Vec<_>>()
                    .join(" ");
                items.push(Chosen {
                    text: format!("step {} ({what}): {v}", i + 1),
                    value: v,
                    question: None,
                });
            }
        }
        for (q, o) in &self.glance.unasked {
            if !items.iter().any(|c| c.text == *o) {
                items.push(Chosen {
                    text: o.clone(),
                    value: o.clone(),
                    question: Some(q.clone()),
                });
            }
        }
        items.truncate(MOST);
        items
    }

    /// The person's answer to the glance: nothing, or a word that keeps them, ends the
    /// session; anything else goes to the model with the choices, for one more plan.
    pub(super) fn on_glance(&mut self, ask: Ask, answers: Vec<Option<String>>) -> Vec<Event> {
        let Some(q) = ask.questions.into_iter().next() else {
            return Vec::new();
        };
        let answer = answers
            .into_iter()
            .next()
            .flatten()
            .map(|a| a.trim().to_string())
            .filter(|a| !a.is_empty());
        let keeps = answer.as_deref().is_none_or(keeps_them);
        let corrected = match &answer {
            Some(a) if !keeps => corrections(a, q.chosen.len()),
            _ => 0,
        };
        let confirmation = Confirmation {
            round: ask.round,
            items: q.chosen.clone(),
            answer: answer.clone(),
            corrected,
        };
        self.glance.confirmations.push(confirmation.clone());
        let mut events = vec![
            Event::Answered {
                round: ask.round,
                answers: vec![QA {
                    question: q.text.clone(),
                    answer: answer.clone(),
                    from_check: false,
                    confirms: None,
                    remembered: false,
                }],
            },
            Event::Confirmed {
                round: ask.round,
                confirmation,
            },
        ];
        let reason = self
            .glance
            .finishing
            .take()
            .unwrap_or(FinishReason::NothingMissing);
        match answer {
            Some(a) if !keeps => {
                self.one_more_round(prompt::corrections_message(self.cfg.strategy, &q.chosen, &a));
            }
            _ => events.push(self.finish(reason)),
        }
        events
    }
}

/// The plan's own answer to a question of where things are, when it has one: the
/// LOCATION a step gives each thing, else what its FIND step assumes or notes ("I will
/// look for the egg (refrigerator).").
/// Such a question states its default in the plan; the glance shows it.
pub(super) fn plan_default(
    plan: &Plan,
    question: &str,
    vocabulary: &crate::check::Vocabulary,
) -> Option<String> {
    let fact = fact_of(question);
    if fact.aspects != [crate::check::Aspect::Place] || fact.things.is_empty() {
        return None;
    }
    let mut parts = Vec::new();
    for thing in &fact.things {
        // Only steps that find or take the thing say where it is: a PLACE step's
        // LOCATION is where it goes.
        let steps = || {
            plan.steps.iter().filter(|s| {
                matches!(
                    vocabulary.kind(&s.action),
                    Some(ActionKind::Find | ActionKind::Grasp)
                ) && s
                    .object
                    .as_deref()
                    .is_some_and(|o| crate::check::names(o).contains(thing))
            })
        };
        // Where a step says it is, else how the plan's search for it goes.
        let place = steps().find_map(|s| stated(s, "LOCATION")).or_else(|| {
            steps()
                .filter(|s| vocabulary.kind(&s.action) == Some(ActionKind::Find))
                .find_map(|s| stated(s, "ASSUMED").or_else(|| stated(s, "NOTE")))
        })?;
        parts.push(format!("the {thing} ({place})"));
    }
    Some(format!("I will look for {}.", parts.join(", ")))
}

/// What a step says under one of its own keys (any case), when it says something.
fn stated(step: &crate::plan::Step, key: &str) -> Option<String> {
    step.extra
        .iter()
        .find(|(k, _)| k.eq_ignore_ascii_case(key))
        .and_then(|(_, v)| crate::plan::value_text(v))
        .map(|v| v.trim().to_string())
        .filter(|v| !v.is_empty() && !crate::reply::is_none(v))
}

/// The glance as one question: the choices numbered, and what the person may do.
fn chosen_text(items: &[Chosen]) -> String {
    let list: Vec<String> = items
        .iter()
        .enumerate()
        .map(|(i, c)| format!("{}) {}", i + 1, c.text.trim_end_matches('.')))
        .collect();
    format!(
        "{CHOSEN_PREFIX} {}. Say what to change (by number), or leave it empty to keep them.",
        list.join("; ")
    )
}

/// Whether an answer keeps every choice: "ok", "fine", "keep them", "no changes",
/// "looks good", "yes" alone.
fn keeps_them(answer: &str) -> bool {
    let a = answer.to_lowercase();
    let words = super::answer_words(&a);
    const KEEP: [&str; 15] = [
        "ok", "okay", "fine", "yes", "good", "keep", "sure", "great", "perfect", "right", "correct",
        "agreed", "no", "none", "nothing",
    ];
    const FILLER: [&str; 7] = ["all", "them", "it", "that", "is", "looks", "sounds"];
    const PHRASES: [&str; 6] = [
        "no change",
        "nothing to change",
        "all good",
        "as it is",
        "go ahead",
        "leave them",
    ];
    let said = PHRASES.iter().any(|p| a.contains(p)) && words.len() <= 6;
    let short = words.len() <= 3 && words.iter().all(|w| KEEP.contains(w) || FILLER.contains(w));
    said || short
}

/// How many choices an answer corrects: the numbers it names among them ("2: the
/// small pan. 4) three minutes"), else one.
fn corrections(answer: &str, items: usize) -> u32 {
    let mut named: Vec<usize> = Vec::new();
    let chars: Vec<char> = answer.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        if chars[i].is_ascii_digit() && (i == 0 || !chars[i - 1].is_alphanumeric()) {
            let start = i;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            let n: usize = chars[start..i].iter().collect::<String>().parse().unwrap_or(0);
            // A number that names a choice is followed by a mark (":", ")", ".", "-");
            // "3 minutes" is a value.
            let marked = chars.get(i).is_some_and(|c| [':', ')', '.', '-'].contains(c));
            if marked && (1..=items).contains(&n) && !named.contains(&n) {
                named.push(n);
            }
        } else {
            i += 1;
        }
    }
    named.len().max(1) as u32
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_answer_keeps_the_choices_or_corrects_some_by_number() {
        for keep in [
            "ok",
            "Fine.",
            "Looks good",
            "keep them",
            "No changes.",
            "yes",
            "That is fine",
        ] {
            assert!(super::keeps_them(keep), "{keep}");
        }
        for change in [
            "2: use the small pan",
            "No, cook them longer.",
            "Use the red mug instead.",
            "no salt",
        ] {
            assert!(!super::keeps_them(change), "{change}");
        }
        assert_eq!(super::corrections("2: the small pan. 4) three minutes", 5), 2);
        assert_eq!(super::corrections("Cook them 3 minutes.", 5), 1);
        assert_eq!(super::corrections("9: nothing", 5), 1, "no such choice");
    }
}
