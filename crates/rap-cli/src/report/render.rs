//! The renderings of a report: Markdown, and one offline HTML file with inline SVG charts
//! and a contents list. Both write the [`Document`] that `report/mod.rs` builds once; they
//! decide nothing of what it says.

use super::document::{Block, Document};
use rap_core::Mark;
use rap_eval::stats::Interval;
use std::fmt::Write;

fn esc_md(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

fn esc_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn mark(m: Mark) -> &'static str {
    match m {
        Mark::Same => "",
        Mark::Changed => "~",
        Mark::Added => "+",
        Mark::Removed => "−",
    }
}

fn md_table(out: &mut String, head: &[&str], rows: &[Vec<String>]) {
    let _ = writeln!(out, "| {} |", head.join(" | "));
    let _ = writeln!(out, "|{}", head.iter().map(|_| "---|").collect::<String>());
    for r in rows {
        let _ = writeln!(
            out,
            "| {} |",
            r.iter().map(|c| esc_md(c)).collect::<Vec<_>>().join(" | ")
        );
    }
}

/// A horizontal bar chart as SVG: one bar per (label, value).
pub fn bar_chart(title: &str, bars: &[(String, Interval)], fmt: &dyn Fn(f64) -> String) -> String {
    let row = 22.0;
    let label_w = 260.0;
    let bar_w = 320.0;
    let height = 30.0 + row * bars.len() as f64;
    let max = bars
        .iter()
        .map(|b| b.1.high())
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{height}\" role=\"img\" aria-label=\"{}\">\
         <text x=\"4\" y=\"16\" font-weight=\"bold\" font-size=\"13\">{}</text>",
        label_w + bar_w + 80.0,
        esc_html(title),
        esc_html(title)
    );
    for (i, (label, iv)) in bars.iter().enumerate() {
        let v = &iv.mean;
        let y = 26.0 + row * i as f64;
        let w = (v / max * bar_w).max(1.0);
        let colour = if label.contains("compact") {
            BAR_COLOURS[0].1
        } else {
            BAR_COLOURS[1].1
        };
        let _ = write!(
            svg,
            "<text x=\"4\" y=\"{}\" font-size=\"12\">{}</text><rect x=\"{label_w}\" y=\"{y}\" width=\"{w:.1}\" height=\"{}\" fill=\"{colour}\"/>\
             <text x=\"{}\" y=\"{}\" font-size=\"12\">{}</text>",
            y + 14.0,
            esc_html(label),
            row - 6.0,
            label_w + (iv.high() / max * bar_w).max(w) + 4.0,
            y + 14.0,
            esc_html(&match iv.half {
                Some(h) => format!("{} ± {}", fmt(*v), fmt(h)),
                None => fmt(*v),
            })
        );
        // The 95 % interval as a whisker over the bar.
        if let Some(h) = iv.half {
            let (x0, x1) = (
                label_w + ((v - h).max(0.0) / max * bar_w),
                label_w + ((v + h) / max * bar_w),
            );
            let ym = y + (row - 6.0) / 2.0;
            let _ = write!(
                svg,
                "<path class=\"ci\" d=\"M{x0:.1} {ym:.1}H{x1:.1}M{x0:.1} {:.1}V{:.1}M{x1:.1} {:.1}V{:.1}\" stroke=\"#222\" fill=\"none\"/>",
                ym - 4.0,
                ym + 4.0,
                ym - 4.0,
                ym + 4.0
            );
        }
    }
    svg.push_str("</svg>");
    svg
}

fn html_table(out: &mut String, head: &[&str], rows: &[Vec<String>]) {
    out.push_str("<table><thead><tr>");
    for h in head {
        let _ = write!(out, "<th>{}</th>", esc_html(h));
    }
    out.push_str("</tr></thead><tbody>");
    for r in rows {
        out.push_str("<tr>");
        for c in r {
            let _ = write!(out, "<td>{}</td>", esc_html(c));
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>");
}

/// An id for an anchor, from a title: lowercase letters, digits and dashes, unique
/// within the page.
fn anchor(title: &str, taken: &mut Vec<String>) -> String {
    let mut id = String::new();
    for c in title.chars().flat_map(char::to_lowercase) {
        if c.is_ascii_alphanumeric() {
            id.push(c);
        } else if !id.ends_with('-') {
            id.push('-');
        }
    }
    let base = id.trim_matches('-').to_string();
    let base = if base.is_empty() {
        "section".to_string()
    } else {
        base
    };
    let mut id = base.clone();
    let mut n = 2;
    while taken.contains(&id) {
        id = format!("{base}-{n}");
        n += 1;
    }
    taken.push(id.clone());
    id
}

/// The colours of the charts' bars, by strategy, as the legend names them.
const BAR_COLOURS: [(&str, &str); 2] = [("compact", "#2a7ab0"), ("paper", "#d08b2c")];

/// A block in Markdown, ending with a newline; `None` for what Markdown does not show.
fn md_block(b: &Block) -> Option<String> {
    let mut out = String::new();
    match b {
        Block::Para(t) => out = format!("{t}\n"),
        Block::Heading(t) => out = format!("### {t}\n"),
        Block::Table(head, rows) => md_table(
            &mut out,
            &head.iter().map(String::as_str).collect::<Vec<_>>(),
            rows,
        ),
        Block::List(items) => {
            for i in items {
                let _ = writeln!(out, "- {}", i.replace('\n', " "));
            }
        }
        Block::Plans(c) => {
            let _ = writeln!(out, "### {}\n", c.title);
            let _ = writeln!(out, "| | {} | {} |\n|---|---|---|", c.left_title, c.right_title);
            for (m, l, r) in &c.rows {
                let _ = writeln!(out, "| {} | {} | {} |", mark(*m), esc_md(l), esc_md(r));
            }
            out.push_str("\n+ only in (b), − only in (a), ~ changed.\n");
            match &c.findings {
                Some(f) if f.is_empty() => out.push_str("\nWorld check on (b): nothing found.\n"),
                Some(f) => {
                    out.push_str("\nWorld check on (b):\n\n");
                    for line in f {
                        let _ = writeln!(out, "- {}", esc_md(line));
                    }
                }
                None => {}
            }
        }
        Block::Charts { .. } => return None,
    }
    Some(out)
}

/// The report as Markdown.
pub fn markdown(doc: &Document) -> String {
    let mut out = String::from("# rap experiment report\n");
    for line in &doc.opening {
        let _ = write!(out, "\n{line}\n");
    }
    for s in &doc.sections {
        let blocks: Vec<String> = s.blocks.iter().filter_map(md_block).collect();
        if blocks.is_empty() {
            continue;
        }
        let _ = write!(out, "\n## {}\n\n{}", s.title, blocks.join("\n"));
    }
    out
}

/// Text for HTML, with `*x*` as emphasis.
fn html_text(t: &str) -> String {
    let escaped = esc_html(t);
    let mut out = String::new();
    for (i, part) in escaped.split('*').enumerate() {
        if i % 2 == 1 {
            let _ = write!(out, "<i>{part}</i>");
        } else {
            out.push_str(part);
        }
    }
    out
}

fn html_block(out: &mut String, b: &Block) {
    match b {
        Block::Para(t) => {
            let _ = write!(out, "<p>{}</p>", html_text(t));
        }
        Block::Heading(t) => {
            let _ = write!(out, "<h3>{}</h3>", esc_html(t));
        }
        Block::Table(head, rows) => {
            html_table(out, &head.iter().map(String::as_str).collect::<Vec<_>>(), rows)
        }
        Block::List(items) => {
            out.push_str("<ul>");
            for i in items {
                let _ = write!(out, "<li>{}</li>", esc_html(i));
            }
            out.push_str("</ul>");
        }
        Block::Plans(c) => {
            // Folded: four plan tables a scenario would make the page one long scroll.
            let _ = write!(
                out,
                "<details><summary>{}</summary><table><thead><tr><th></th><th>{}</th><th>{}</th></tr></thead><tbody>",
                esc_html(&c.title),
                esc_html(&c.left_title),
                esc_html(&c.right_title)
            );
            for (m, l, r) in &c.rows {
                let class = match m {
                    Mark::Same => "same",
                    Mark::Changed => "changed",
                    Mark::Added => "added",
                    Mark::Removed => "removed",
                };
                let _ = write!(
                    out,
                    "<tr class=\"{class}\"><td class=\"m\">{}</td><td class=\"l\">{}</td><td class=\"r\">{}</td></tr>",
                    mark(*m),
                    esc_html(l),
                    esc_html(r)
                );
            }
            out.push_str("</tbody></table><p>+ only in (b), − only in (a), ~ changed.</p>");
            match &c.findings {
                Some(f) if f.is_empty() => out.push_str("<p>World check on (b): nothing found.</p>"),
                Some(f) => {
                    out.push_str("<p>World check on (b):</p><ul>");
                    for line in f {
                        let _ = write!(out, "<li>{}</li>", esc_html(line));
                    }
                    out.push_str("</ul>");
                }
                None => {}
            }
            out.push_str("</details>");
        }
        Block::Charts { svgs, strategies } => {
            out.push_str("<p class=\"legend\">");
            for (strategy, colour) in BAR_COLOURS
                .iter()
                .filter(|(s, _)| strategies.iter().any(|r| r == s))
            {
                let _ = write!(
                    out,
                    "<span class=\"swatch\" style=\"background:{colour}\"></span> {strategy} strategy "
                );
            }
            out.push_str("· whiskers: 95 % confidence interval</p><div class=\"charts\">");
            for c in svgs {
                out.push_str(c);
            }
            out.push_str("</div>");
        }
    }
}

/// The report as one HTML file with inline styles and SVG (it opens offline): a contents
/// list of its sections, the per-scenario plan comparisons folded.
pub fn html(doc: &Document) -> String {
    let mut out = String::from(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>rap experiment report</title><style>\
         body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;margin:1em 0}\
         td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px;vertical-align:top}th{background:#f3f3f3}\
         tr.added td.r{background:#e3f6e3}tr.removed td.l{background:#fbe3e3}tr.changed td{background:#fff6d6}\
         td.m{font-weight:bold;text-align:center}.charts svg{display:block;margin:1em 0;max-width:100%;height:auto}\
         .swatch{display:inline-block;width:1em;height:1em;vertical-align:middle}\
         details{margin:.5em 0}summary{cursor:pointer;font-weight:bold}nav li{margin:.2em 0}\
         @media (max-width:700px){body{margin:.5em}table{display:block;overflow-x:auto}}\
         </style></head><body><h1>rap experiment report</h1>",
    );
    for line in &doc.opening {
        let _ = write!(out, "<p>{}</p>", esc_html(line));
    }
    let mut taken = Vec::new();
    let ids: Vec<String> = doc
        .sections
        .iter()
        .map(|s| anchor(&s.title, &mut taken))
        .collect();
    out.push_str("<nav aria-label=\"Contents\"><h2>Contents</h2><ul>");
    for (s, id) in doc.sections.iter().zip(&ids) {
        let _ = write!(out, "<li><a href=\"#{id}\">{}</a></li>", esc_html(&s.title));
    }
    out.push_str("</ul></nav>");
    for (s, id) in doc.sections.iter().zip(&ids) {
        let _ = write!(out, "<section><h2 id=\"{id}\">{}</h2>", esc_html(&s.title));
        for b in &s.blocks {
            html_block(&mut out, b);
        }
        out.push_str("</section>");
    }
    out.push_str("</body></html>\n");
    out
}
