//! What of a reply reaches the person: the questions kept after the round's limits,
//! deduplication and what the robot finds itself, those answered from memory, and the
//! check's facts nobody asked about.

use super::glance;
use super::*;

impl Session {
    /// Stage 4: what reaches the person. The check's missing facts go to the model (or,
    /// with `check_asks`, to the person as the check's questions); questions the round
    /// limit deferred come first; one question per fact; what the robot can find itself,
    /// or `ask` leaves to the model, is not asked, and the model is told all of it.
    pub(super) fn decide_stage(
        &mut self,
        round: u32,
        plan: Plan,
        parsed: ParsedReply,
        findings: Vec<Finding>,
        events: &mut Vec<Event>,
    ) {
        let mut questions = parsed.questions;
        self.glance.new_plan();
        self.remember_for(&plan);
        let open = self.open_facts(&findings, &questions);
        let from_check: Vec<Question> = if self.cfg.check_asks {
            open.iter().filter_map(check_question).collect()
        } else {
            Vec::new()
        };
        self.unstated = if self.cfg.check_asks { Vec::new() } else { open };
        let safety_asks: Vec<Question> = self.safety_asks.iter().map(|(_, q)| q.clone()).collect();
        let nothing_missing = parsed.nothing_missing && from_check.is_empty() && safety_asks.is_empty();
        self.accept_plan(
            round,
            plan.clone(),
            &parsed.analysis,
            nothing_missing,
            findings,
            events,
        );
        self.told_back.clear();

        let mut carried = if nothing_missing {
            self.deferred.clear();
            Vec::new()
        } else {
            self.still_deferred(&plan, &parsed.analysis, &questions)
        };
        carried.append(&mut questions);
        // Safety first: the person hears what could go wrong before anything else.
        questions = safety_asks;
        questions.append(&mut carried);
        questions.extend(from_check);

        if questions.is_empty() || nothing_missing {
            let reason = if nothing_missing {
                FinishReason::NothingMissing
            } else {
                FinishReason::NoQuestions
            };
            self.finish_or_follow_up(round, reason, events);
            return;
        }
        if round >= self.cfg.budget.max_rounds {
            events.push(self.finish(FinishReason::MaxRounds));
            return;
        }

        let fresh = self.not_asked_before(round, questions, events);
        if fresh.is_empty() {
            self.finish_or_follow_up(round, FinishReason::NoNewQuestions, events);
            return;
        }
        let mut fresh = self.recall_stage(round, fresh, events);
        // A question of where things are that the plan already answers has that default.
        for q in fresh.iter_mut().filter(|q| q.otherwise.is_none()) {
            q.otherwise = glance::plan_default(&plan, &q.text, &self.cfg.profile.vocabulary);
        }
        let Some(mut fresh) = self.for_the_person(round, fresh, events) else {
            return;
        };
        if fresh.is_empty() {
            // Nothing worth asking: the plan stands with the model's defaults.
            self.finish_or_follow_up(round, FinishReason::NoQuestions, events);
            return;
        }
        for (n, q) in fresh.iter_mut().enumerate() {
            q.id = format!("r{round}q{}", n + 1);
        }
        // The safety questions that reach the person are asked: once each.
        for (k, q) in std::mem::take(&mut self.safety_asks) {
            if fresh.iter().any(|f| f.text == q.text) {
                self.safety_done.push((k, q.text));
            }
        }
        let ask = Ask {
            round,
            plan,
            analysis: parsed.analysis,
            questions: fresh.clone(),
        };
        events.push(Event::Asked {
            round,
            questions: fresh,
        });
        self.state = State::NeedAnswers(ask);
    }

    /// What the household told before about the things this plan names is told too.
    fn remember_for(&mut self, plan: &Plan) {
        if self.cfg.memory.is_empty() {
            return;
        }
        let more: Vec<i64> = self
            .cfg
            .memory
            .relevant(
                &crate::memory::task_things(&self.cfg.command, Some(plan)),
                &self.given,
            )
            .iter()
            .map(|m| m.id)
            .collect();
        self.given.extend(&more);
        self.newly_given.extend(more);
    }

    /// What the round limit deferred comes first, unless the new reply settles it: the
    /// model asks it again (`asked`), assumes it, or no longer says it is missing.
    fn still_deferred(&mut self, plan: &Plan, analysis: &str, asked: &[Question]) -> Vec<Question> {
        let model_facts: Vec<Fact> = asked.iter().map(|q| fact_of(&q.text)).collect();
        let assumed = assumed_text(plan).to_lowercase();
        let analysis = analysis.to_lowercase();
        let mut carried = Vec::new();
        for q in std::mem::take(&mut self.deferred) {
            let fact = fact_of(&q.text);
            let again = model_facts.iter().any(|m| m.covers(&fact) || fact.covers(m));
            let settled = fact.things.iter().any(|t| assumed.contains(t.as_str()));
            let still = fact.things.iter().any(|t| analysis.contains(t.as_str()));
            if !again && !settled && still {
                carried.push(q);
            }
        }
        carried
    }

    /// No question twice: against every fact asked before and within this reply.
    fn not_asked_before(
        &mut self,
        round: u32,
        questions: Vec<Question>,
        events: &mut Vec<Event>,
    ) -> Vec<Question> {
        // No question twice: against every fact asked before and within this reply.
        let mut seen: Vec<(String, Fact)> = self
            .questions
            .iter()
            .map(|q| q.text.as_str())
            .chain(self.recalled.iter().map(|r| r.question.as_str()))
            .map(|t| (question_key(t), fact_of(t)))
            .collect();
        let mut fresh = Vec::new();
        for q in questions {
            let key = question_key(&q.text);
            let fact = fact_of(&q.text);
            if seen.iter().any(|(k, f)| *k == key || f.covers(&fact)) {
                self.skip(round, q, SkipReason::AlreadyAsked, events);
            } else {
                seen.push((key, fact));
                fresh.push(q);
            }
        }
        fresh
    }

    /// What of the fresh questions goes to the person: not what the robot finds itself,
    /// nor what `ask` leaves to the model, critical ones first, within the session's and
    /// the round's limits (the rest skipped, saying why). `None` when the question budget
    /// was spent and the session ended.
    fn for_the_person(
        &mut self,
        round: u32,
        mut fresh: Vec<Question>,
        events: &mut Vec<Event>,
    ) -> Option<Vec<Question>> {
        // Where a thing the scene lists is: the robot searches for it itself.
        if self.cfg.profile.can_search && self.cfg.budget.ask != AskLevel::All {
            let scene = self.cfg.scene.clone().unwrap_or_default();
            let (own, keep): (Vec<Question>, Vec<Question>) =
                fresh.into_iter().partition(|q| robot_finds(&scene, &q.text));
            fresh = keep;
            for q in own {
                self.skip(round, q, SkipReason::RobotFinds, events);
            }
        }
        // A question the model gave no importance (the paper's prompt asks for none) counts
        // as useful, and says so: one vocabulary in the log, --json and the API.
        for q in &mut fresh {
            q.importance.get_or_insert(Importance::Useful);
        }
        // Critical questions first, so that a tight budget spends on them; the deferred
        // keep their place ahead of new ones of the same importance (the sort is stable).
        fresh.sort_by_key(|q| q.importance.unwrap_or(Importance::Useful));
        // What `ask` does not admit is left to the model's default (it is told so).
        let ask_level = self.cfg.budget.ask;
        let (admitted, below): (Vec<Question>, Vec<Question>) =
            fresh.into_iter().partition(|q| ask_level.admits(q.importance));
        fresh = admitted;
        for q in below {
            if !self
                .settled_all
                .iter()
                .any(|t| question_key(t) == question_key(&q.text))
            {
                self.settled_all.push(q.text.clone());
            }
            self.skip(round, q, SkipReason::BelowAsk, events);
        }
        // Under a budget, with the glance on: what is not critical and has a default is
        // settled by it; the person sees it among the model's choices at the end.
        if self.cfg.confirm_defaults && self.cfg.budget.max_questions.is_some() {
            let (settled, ask): (Vec<Question>, Vec<Question>) = fresh.into_iter().partition(|q| {
                q.importance != Some(Importance::Critical)
                    && !q.from_check
                    && !q.text.starts_with(SAFETY_PREFIX)
                    && q.otherwise.is_some()
            });
            fresh = ask;
            for q in settled {
                self.skip(round, q, SkipReason::HasDefault, events);
            }
        }
        // A safety question is no question about the task but leave to run a hazard: the
        // budget never drops it (a plan it holds is never final unasked), nor counts it.
        let (safety, rest): (Vec<Question>, Vec<Question>) =
            fresh.into_iter().partition(|q| q.text.starts_with(SAFETY_PREFIX));
        fresh = rest;
        if let Some(max) = self.cfg.budget.max_questions {
            let left = max.saturating_sub(self.questions_spent()) as usize;
            if left == 0 && !fresh.is_empty() && safety.is_empty() {
                // The model was told that no more are answered: the plan stands with its
                // defaults, and the person hears which questions went unasked.
                for q in fresh {
                    self.skip(round, q, SkipReason::OverBudget, events);
                }
                self.finish_or_glance(round, FinishReason::MaxQuestions, events);
                return None;
            }
            for q in fresh.drain(left.min(fresh.len())..) {
                self.skip(round, q, SkipReason::OverBudget, events);
            }
        }
        if let Some(n) = self.cfg.budget.questions_per_round {
            let n = (n as usize).saturating_sub(safety.len());
            for q in fresh.drain(n.min(fresh.len())..) {
                // Kept, to be asked first next round.
                self.deferred.push(q.clone());
                self.skip(round, q, SkipReason::OverRoundLimit, events);
            }
        }
        let mut out = safety;
        out.append(&mut fresh);
        Some(out)
    }

    /// What the household told before answers: a question a trusted remembered fact
    /// answers is answered from it (logged as recalled, told to the model as such); one
    /// whose fact is to be confirmed is asked as a confirmation. The questions left.
    pub(super) fn recall_stage(
        &mut self,
        round: u32,
        fresh: Vec<Question>,
        events: &mut Vec<Event>,
    ) -> Vec<Question> {
        if self.cfg.memory.is_empty() {
            return fresh;
        }
        let mut keep = Vec::new();
        let mut recalled = Vec::new();
        for mut q in fresh {
            if q.text.starts_with(SAFETY_PREFIX) {
                keep.push(q);
                continue;
            }
            match self.cfg.memory.recall(&q.text).cloned() {
                Some(m) if m.trusted() => recalled.push(Recall {
                    question: q.text,
                    answer: m.answer,
                    memory: m.id,
                }),
                Some(m) => {
                    q.text = crate::memory::confirmation_question(&q.text, &m);
                    q.confirms = Some(m.id);
                    keep.push(q);
                }
                None => keep.push(q),
            }
        }
        if !recalled.is_empty() {
            for r in &recalled {
                if !self.given.contains(&r.memory) {
                    self.given.push(r.memory);
                }
                self.recalled_now.push(QA {
                    question: r.question.clone(),
                    answer: Some(r.answer.clone()),
                    from_check: false,
                    confirms: None,
                    remembered: true,
                });
            }
            self.recalled.extend(recalled.iter().cloned());
            events.push(Event::Recalled {
                round,
                answers: recalled,
            });
        }
        keep
    }

    /// The remembered facts told to the model, as lines.
    pub(super) fn told_lines(&self, ids: &[i64]) -> Vec<String> {
        ids.iter()
            .filter_map(|id| self.cfg.memory.get(*id))
            .map(Remembered::told_line)
            .collect()
    }

    /// The check's missing facts that nobody has asked about before, nor these questions
    /// of the model's ask about.
    pub(super) fn open_facts(&self, findings: &[Finding], questions: &[Question]) -> Vec<Finding> {
        let asked: Vec<Fact> = self
            .questions
            .iter()
            .map(|q| fact_of(&q.text))
            .chain(self.recalled.iter().map(|r| fact_of(&r.question)))
            .chain(questions.iter().map(|q| fact_of(&q.text)))
            .collect();
        findings
            .iter()
            .filter(|f| f.kind == FindingKind::MissingFact)
            .filter(|f| {
                let fact = fact_of_finding(f);
                !asked.iter().any(|q| fact.asked_by(q))
            })
            .cloned()
            .collect()
    }

    /// A question not put to the person: logged, and told to the model.
    pub(super) fn skip(&mut self, round: u32, q: Question, reason: SkipReason, events: &mut Vec<Event>) {
        if !q.from_check {
            self.told_back.push((q.text.clone(), reason));
        }
        if matches!(
            reason,
            SkipReason::OverBudget | SkipReason::BelowAsk | SkipReason::HasDefault
        ) {
            self.glance.unasked(&q);
        }
        events.push(Event::Skipped {
            round,
            question: q.text,
            reason,
            otherwise: q.otherwise,
        });
    }

    /// The model asks nothing more (or nothing that reaches the person): the session ends,
    /// unless facts the check finds missing are still open and no such request has been
    /// made yet (at most one in a session): then the model hears of them once.
    pub(super) fn finish_or_follow_up(&mut self, round: u32, reason: FinishReason, events: &mut Vec<Event>) {
        if (!self.recalled_now.is_empty() || !self.newly_given.is_empty())
            && round < self.cfg.budget.max_rounds
        {
            // Every question left was answered from memory, or the plan uses things the
            // household told about before and the model has not heard: it gets them.
            self.next_round_message(&[]);
            self.state = State::NeedModel;
            return;
        }
        self.recalled_now.clear();
        if self.unstated.is_empty() || self.followed_up || round >= self.cfg.budget.max_rounds {
            self.finish_or_glance(round, reason, events);
            return;
        }
        self.followed_up = true;
        events.push(Event::Unstated {
            round,
            facts: self.unstated.iter().map(|f| f.message.clone()).collect(),
        });
        self.next_round_message(&[]);
        self.state = State::NeedModel;
    }
}

/// The check's missing fact as a critical question (with `check_asks`).
fn check_question(f: &Finding) -> Option<Question> {
    Some(Question {
        text: f.question.clone()?,
        importance: Some(Importance::Critical),
        reason: Some(f.message.clone()),
        from_check: true,
        ..Default::default()
    })
}
