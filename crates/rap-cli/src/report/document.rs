//! The report as a document: what it says, built once by `report/mod.rs` and written by
//! `render.rs` as Markdown or HTML.

use rap_core::Mark;

/// One comparison of two plans, ready for either output format.
pub struct Comparison {
    /// What is compared.
    pub title: String,
    /// The left plan's heading.
    pub left_title: String,
    /// The right plan's heading.
    pub right_title: String,
    /// The aligned steps: how each changed, left and right.
    pub rows: Vec<(Mark, String, String)>,
    /// The world check's findings on (b), one line each (Experiment 1's final RAP).
    pub findings: Option<Vec<String>>,
}

/// One piece of a report section, as both renderings show it.
pub enum Block {
    /// A paragraph; `*x*` is emphasis.
    Para(String),
    /// A sub-heading.
    Heading(String),
    /// A table.
    Table(Vec<String>, Vec<Vec<String>>),
    /// A bulleted list.
    List(Vec<String>),
    /// Two plans side by side with what changed (folded in HTML).
    Plans(Comparison),
    /// The strategies' bar charts with their legend (HTML only: inline SVG).
    Charts {
        /// The charts.
        svgs: Vec<String>,
        /// The strategies that ran, which the legend names (no other).
        strategies: Vec<String>,
    },
}

/// A section of the report: a title and its blocks.
pub struct Section {
    /// Its title.
    pub title: String,
    /// What it holds.
    pub blocks: Vec<Block>,
}

/// The report as a document: its opening lines and its sections, built once from the
/// databases; `render::markdown` and `render::html` write it.
pub struct Document {
    /// The lines before the first section.
    pub opening: Vec<String>,
    /// The sections.
    pub sections: Vec<Section>,
}
