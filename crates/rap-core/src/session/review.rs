//! The review gate (approve, edit, or reject with a reason that goes back as one more
//! round) and a session rebuilt from its log.

use super::*;

impl Session {
    /// Feeds the person's review of the final plan. Approving or editing ends the
    /// session again with the reviewed plan (a new `finished` event); rejecting sends the
    /// reason to the model as one more round, beyond `max_rounds` if need be.
    pub fn on_review(&mut self, review: Review) -> Result<Vec<Event>, ReviewError> {
        let State::Done(outcome) = &self.state else {
            return Err(ReviewError::NoFinalPlan);
        };
        if outcome.final_plan.is_none() {
            return Err(ReviewError::NoFinalPlan);
        }
        if outcome.approved() {
            return Err(ReviewError::AlreadyReviewed);
        }
        let mut outcome = outcome.clone();
        let (record, plan) = match review {
            Review::Approve => (
                ReviewRecord {
                    decision: ReviewDecision::Approved,
                    edits: Vec::new(),
                    reason: None,
                },
                None,
            ),
            Review::Edit { plan, edits } => {
                if plan.steps.is_empty() {
                    return Err(ReviewError::EmptyPlan);
                }
                (
                    ReviewRecord {
                        decision: ReviewDecision::Edited,
                        edits,
                        reason: None,
                    },
                    Some(plan),
                )
            }
            Review::Reject { reason } => {
                let reason = reason.trim().to_string();
                if reason.is_empty() {
                    return Err(ReviewError::NoReason);
                }
                let text = prompt::rejection_message(self.cfg.strategy, &reason);
                self.one_more_round(text);
                return Ok(vec![Event::Reviewed {
                    decision: ReviewDecision::Rejected,
                    edits: Vec::new(),
                    plan: None,
                    reason: Some(reason),
                }]);
            }
        };
        if let Some(plan) = &plan {
            self.last_plan = Some(plan.clone());
            outcome.final_plan = Some(plan.clone());
            outcome.findings = self.check_plan(plan);
            outcome.still_open = crate::check::summary(&outcome.findings);
        }
        let event = Event::Reviewed {
            decision: record.decision,
            edits: record.edits.clone(),
            plan,
            reason: None,
        };
        outcome.review = Some(record);
        self.state = State::Done(outcome.clone());
        Ok(vec![event, Event::Finished { outcome }])
    }

    /// Feeds how the final plan fared when a front-end ran it. A failure goes back to the
    /// model as one more round (the executor's message, the missing precondition, the
    /// world around it), while `execute_feedback` repairs remain; otherwise the session
    /// ends again, its outcome carrying the run. A plan still to be reviewed is reviewed
    /// first: only a final plan that may leave is run.
    pub fn on_execution(&mut self, run: crate::execution::Execution) -> Result<Vec<Event>, ReviewError> {
        let State::Done(outcome) = &self.state else {
            return Err(ReviewError::NoFinalPlan);
        };
        if outcome.final_plan.is_none() {
            return Err(ReviewError::NoFinalPlan);
        }
        let mut outcome = outcome.clone();
        self.executions += 1;
        let executed = Executed {
            attempts: self.executions,
            run,
        };
        let event = Event::Executed {
            execution: executed.clone(),
        };
        if !executed.run.goal_success && self.executions <= self.cfg.execute_feedback {
            let feedback =
                crate::execution::feedback_message(&executed.run, prompt::revise_line(self.cfg.strategy));
            // Only MASTER can settle it (which of several objects): asked first, the
            // answer goes back with the failure.
            if let Some(text) = executed.run.question.clone() {
                let question = Question {
                    // Apart from the round's own questions (r2q1, ...): r2e1, the first run's.
                    id: format!("r{}e{}", self.round, self.executions),
                    text,
                    importance: Some(Importance::Critical),
                    reason: Some(format!(
                        "the plan failed when it was run: {}",
                        executed.run.summary()
                    )),
                    ..Default::default()
                };
                let ask = Ask {
                    round: self.round,
                    plan: outcome.final_plan.clone().unwrap_or_default(),
                    analysis: self.last_analysis.clone(),
                    questions: vec![question.clone()],
                };
                self.feedback = Some(feedback);
                self.state = State::NeedAnswers(ask);
                let asked = Event::Asked {
                    round: self.round,
                    questions: vec![question],
                };
                return Ok(vec![event, asked]);
            }
            self.one_more_round(feedback);
            return Ok(vec![event]);
        }
        outcome.execution = Some(executed);
        self.state = State::Done(outcome.clone());
        Ok(vec![event, Event::Finished { outcome }])
    }

    /// Sends `text` to the model as one more round after the session had ended (a
    /// rejection, a plan that failed when it was run), beyond `max_rounds` if need be.
    pub(super) fn one_more_round(&mut self, text: String) {
        match self.cfg.strategy {
            Strategy::Paper => self.history.push(ChatMessage::new(Role::User, text)),
            Strategy::Compact => {
                let ledger = self.ledger();
                let state = prompt::compact_state_message(
                    &self.cfg.command,
                    &ledger,
                    &RoundNotes {
                        told_before: self.told_lines(&self.given),
                        settled: self.settled.clone(),
                        ..RoundNotes::default()
                    },
                    self.last_plan.as_ref(),
                );
                self.history = vec![ChatMessage::new(
                    Role::User,
                    format!("{}\n\n{text}", state.content),
                )];
            }
        }
        self.attempt = 0;
        self.cfg.budget.max_rounds = self.cfg.budget.max_rounds.max(self.round + 1);
        self.state = State::NeedModel;
    }

    /// Rebuilds a session from its log's events, as it stood after the last of them:
    /// every reply, round of answers and review is fed again. The replayed session must
    /// make the very events that were logged; a log of other settings (command, robot,
    /// scene, limits) or of a session a front-end ended (stopped, a dead server) is
    /// refused, saying why. A log cut short after a reply (the process died between
    /// its events) replays too: the events it lacks are returned, to be logged.
    pub fn replay(mut cfg: SessionConfig, logged: &[Event]) -> Result<(Session, Vec<Event>), String> {
        // The memory as the session got it, not as it is now.
        if let Some(Event::Started { memory, clarify, .. }) = logged.first() {
            cfg.memory = memory.clone();
            cfg.clarify = clarify.clone();
        }
        let (mut session, started) = Session::new(cfg);
        let mut made = started;
        for event in logged {
            let events = match event {
                Event::Reply {
                    text,
                    usage,
                    usage_estimated,
                    finish_reason,
                    ..
                } => session.on_model_reply(ChatResponse {
                    text: text.clone(),
                    usage: *usage,
                    usage_estimated: *usage_estimated,
                    finish_reason: finish_reason.clone(),
                    top_logprobs: Vec::new(),
                }),
                Event::Answered { answers, .. } => {
                    session.on_answers(answers.iter().map(|qa| qa.answer.clone()).collect())
                }
                Event::Reviewed {
                    decision,
                    edits,
                    plan,
                    reason,
                } => {
                    let review = match (decision, plan) {
                        (ReviewDecision::Approved, _) => Review::Approve,
                        (ReviewDecision::Edited, Some(plan)) => Review::Edit {
                            plan: plan.clone(),
                            edits: edits.clone(),
                        },
                        (ReviewDecision::Edited, None) => return Err("an edit in the log has no plan".into()),
                        (ReviewDecision::Rejected, _) => Review::Reject {
                            reason: reason.clone().unwrap_or_default(),
                        },
                    };
                    session
                        .on_review(review)
                        .map_err(|e| format!("a review in the log: {e}"))?
                }
                Event::Executed { execution } => session
                    .on_execution(execution.run.clone())
                    .map_err(|e| format!("a run in the log: {e}"))?,
                _ => continue,
            };
            made.extend(events);
        }
        let logged: Vec<&Event> = logged
            .iter()
            .filter(|e| !matches!(e, Event::Request { .. }))
            .collect();
        if let Some(i) = (0..logged.len()).find(|&i| Some(logged[i]) != made.get(i)) {
            let what = |e: Option<&Event>| e.map_or("nothing", Event::kind);
            return Err(if i == 0 {
                "it was made with other settings (command, strategy, robot profile, scene or limits)".into()
            } else {
                format!(
                    "it does not replay: its event {} is {}, the replay makes {}",
                    i + 1,
                    what(logged.get(i).copied()),
                    what(made.get(i))
                )
            });
        }
        let missing = made.split_off(logged.len());
        Ok((session, missing))
    }
}
