//! Structured mutations of real replies: a corpus reply with cuts, deletions, insertions
//! and repeats applied, so that the fuzzer explores near-valid replies, where the repairer
//! does most of its work.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;

const REPLIES: [&str; 8] = [
    include_str!("../../crates/rap-core/tests/corpus/paper_round1.txt"),
    include_str!("../../crates/rap-core/tests/corpus/structured.json"),
    include_str!("../../crates/rap-core/tests/corpus/markdown_table.txt"),
    include_str!("../../crates/rap-core/tests/corpus/truncated.txt"),
    include_str!("../../crates/rap-core/tests/corpus/two_raps.txt"),
    include_str!("../../crates/rap-core/tests/corpus/comments.txt"),
    include_str!("../../crates/rap-core/tests/corpus/prose_none.txt"),
    include_str!("../../crates/rap-core/tests/corpus/inline_analysis.txt"),
];

#[derive(Debug, Arbitrary)]
enum Edit {
    Cut(u16),
    Delete(u16, u8),
    Insert(u16, String),
    Repeat(u16, u8, u8),
}

#[derive(Debug, Arbitrary)]
struct Input {
    reply: u8,
    edits: Vec<Edit>,
}

fn boundary(s: &str, i: u16) -> usize {
    let mut i = usize::from(i) % (s.len() + 1);
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fuzz_target!(|input: Input| {
    let mut s = REPLIES[usize::from(input.reply) % REPLIES.len()].to_string();
    for e in input.edits.iter().take(16) {
        match e {
            Edit::Cut(a) => s.truncate(boundary(&s, *a)),
            Edit::Delete(a, n) => {
                let a = boundary(&s, *a);
                let b = boundary(&s, (a + usize::from(*n)).min(u16::MAX as usize) as u16).max(a);
                s.replace_range(a..b, "");
            }
            Edit::Insert(a, t) => {
                let a = boundary(&s, *a);
                s.insert_str(a, t);
            }
            Edit::Repeat(a, n, k) => {
                let a = boundary(&s, *a);
                let b = boundary(&s, (a + usize::from(*n)).min(u16::MAX as usize) as u16).max(a);
                let piece = s[a..b].repeat(usize::from(*k % 32));
                s.insert_str(b, &piece);
            }
        }
        if s.len() > 1 << 20 {
            break;
        }
    }
    let r = rap_core::parse_reply(&s);
    if let Some(plan) = &r.plan {
        assert!(!plan.steps.is_empty());
    }
});
