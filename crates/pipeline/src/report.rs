//! Self-contained HTML reports: Markdown rendered by pulldown-cmark (tables included), with
//! the PNGs it refers to embedded as data URIs.

use std::path::Path;

use base64::Engine;

use crate::PipelineError;

/// A PNG file as a `data:` URI.
pub fn png_data_uri(path: &Path) -> Result<String, PipelineError> {
    let bytes = photopose_io::bounded::read_file(path, photopose_io::limits::MAX_TEXT_BYTES)
        .map_err(|e| PipelineError::file(path, e))?;
    Ok(format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes)))
}

/// `markdown` as HTML (CommonMark with tables).
pub fn markdown_to_html(markdown: &str) -> String {
    let parser = pulldown_cmark::Parser::new_ext(markdown, pulldown_cmark::Options::ENABLE_TABLES);
    let mut html = String::new();
    pulldown_cmark::html::push_html(&mut html, parser);
    html
}

/// A whole page: `title`, a small stylesheet, and `body` (HTML).
pub fn page(title: &str, body: &str) -> String {
    let title = title.replace('&', "&amp;").replace('<', "&lt;");
    format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>{title}</title><style>\
         body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #ccc;padding:3px 8px}}img{{max-width:100%}}.ov{{display:inline-block;width:32%;margin:0.5%}}\
         </style></head><body>{body}</body></html>"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_headings_and_emphasis_become_html() {
        let html = markdown_to_html("# Title\n\n| a | b |\n|---|---|\n| 1 | **2** |\n\nx < y & `code`\n");
        assert!(html.contains("<h1>Title</h1>"), "{html}");
        assert!(
            html.contains("<table>") && html.contains("<th>a</th>") && html.contains("<td><strong>2</strong></td>")
        );
        assert!(html.contains("x &lt; y &amp; <code>code</code>"), "{html}");
    }
}
