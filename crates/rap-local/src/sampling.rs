//! Sampling and grammar: the chat template that renders a request, and the sampler that
//! holds every reply to the reply schema (llguidance).

use super::*;

/// The chat in the model's own template (read from the GGUF), or a plain layout when it
/// has none.
pub(crate) fn render_prompt(loaded: &Loaded, request: &ChatRequest) -> Result<String, ModelError> {
    render(loaded, request, true)
}

/// The chat as the model reads it: with the assistant's turn begun (`reply_next`), or
/// ending in the last message (to know how a reply will be read in the next prompt).
pub(crate) fn render(loaded: &Loaded, request: &ChatRequest, reply_next: bool) -> Result<String, ModelError> {
    let role = |r: Role| match r {
        Role::System => "system",
        Role::User => "user",
        Role::Assistant => "assistant",
    };
    if let Some(tmpl) = &loaded.template {
        let chat: Result<Vec<_>, _> = request
            .messages
            .iter()
            .map(|m| LlamaChatMessage::new(role(m.role).into(), m.content.replace('\0', "")))
            .collect();
        let chat = chat.map_err(|e| fatal(format!("A message could not be passed to the model: {e}.")))?;
        if let Ok(p) = loaded.model.apply_chat_template(tmpl, &chat, reply_next) {
            return Ok(p);
        }
    }
    let mut p = String::new();
    for m in &request.messages {
        p.push_str(&format!("### {}\n{}\n\n", role(m.role), m.content));
    }
    if reply_next {
        p.push_str("### assistant\n");
    }
    Ok(p)
}

/// llguidance constrains each token to the schema; greedy at temperature 0, else sampled.
pub(crate) fn constrained_sampler(
    tok_env: &llguidance::toktrie::TokEnv,
    schema: serde_json::Value,
    temperature: f32,
) -> Result<LlamaSampler, ModelError> {
    // Compact JSON: no whitespace between tokens, so that the reply budget goes to content.
    let mut schema = schema;
    if let Some(obj) = schema.as_object_mut() {
        obj.insert(
            "x-guidance".into(),
            serde_json::json!({"whitespace_flexible": false, "item_separator": ",", "key_separator": ":"}),
        );
    }
    let factory = ParserFactory::new_simple(tok_env)
        .map_err(|e| fatal(format!("The reply schema could not be set up: {e}.")))?;
    let grammar = TopLevelGrammar::from_json_schema(schema);
    let parser = factory.create_parser(grammar);
    let matcher = Matcher::new(parser);
    if let Some(e) = matcher.get_error() {
        return Err(fatal(format!("The reply schema could not be compiled: {e}.")));
    }
    let pick = if temperature <= 0.0 {
        LlamaSampler::greedy()
    } else {
        LlamaSampler::chain_simple([LlamaSampler::temp(temperature), LlamaSampler::dist(0)])
    };
    Ok(LlamaSampler::chain_simple([LlamaSampler::from(matcher), pick]))
}
