//! Any bytes as a model reply: the parser and the JSON repairer must never panic, and
//! must scan within their linear budget.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rap_core::json_repair::{find_json_counted, max_scan, parse_lenient};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let reply = rap_core::parse_reply(&text);
    if let Some(plan) = &reply.plan {
        assert!(!plan.steps.is_empty());
    }
    let (_, cost) = find_json_counted(&text);
    assert!(cost <= max_scan(text.len()) + text.len());
    let _ = parse_lenient(&text, false);
    let _ = parse_lenient(&text, true);
    let _ = rap_core::reply::is_none(&text);
});
