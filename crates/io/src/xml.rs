//! The one XML reader: [`roxmltree`] for the tree, after a streaming pass (quick-xml) that
//! bounds the nesting depth, because roxmltree recurses once per level and a deep document
//! would overflow the stack before any check after parsing could run. No DTD (so no entity
//! expansion and no external entities), no entity but XML's five and character references.

use crate::limits::{MAX_XML_BYTES, MAX_XML_DEPTH, MAX_XML_NODES};

/// Why a document was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum XmlError {
    /// Larger than [`MAX_XML_BYTES`].
    #[error("{0} bytes of XML, above the limit of {MAX_XML_BYTES} (MAX_XML_BYTES)")]
    TooLarge(usize),
    /// Nested deeper than [`MAX_XML_DEPTH`].
    #[error("elements nested deeper than {MAX_XML_DEPTH} levels (MAX_XML_DEPTH) at byte {0}")]
    TooDeep(u64),
    /// Not well-formed, a DTD, an unknown entity, or more than [`MAX_XML_NODES`] nodes.
    #[error("invalid XML: {0}")]
    Invalid(String),
}

/// Parse `text` into a tree, within the limits.
pub fn parse(text: &str) -> Result<roxmltree::Document<'_>, XmlError> {
    if text.len() as u64 > MAX_XML_BYTES {
        return Err(XmlError::TooLarge(text.len()));
    }
    let mut reader = quick_xml::Reader::from_str(text);
    let mut depth = 0u64;
    loop {
        use quick_xml::events::Event;
        match reader.read_event() {
            Ok(Event::Start(_)) => {
                depth += 1;
                if depth > MAX_XML_DEPTH {
                    return Err(XmlError::TooDeep(reader.buffer_position()));
                }
            }
            Ok(Event::End(_)) => depth = depth.saturating_sub(1),
            Ok(Event::Eof) => break,
            Ok(_) => {}
            Err(e) => return Err(XmlError::Invalid(format!("at byte {}: {e}", reader.buffer_position()))),
        }
    }
    let opts = roxmltree::ParsingOptions { allow_dtd: false, nodes_limit: MAX_XML_NODES as u32, ..Default::default() };
    roxmltree::Document::parse_with_options(text, opts).map_err(|e| XmlError::Invalid(e.to_string()))
}

/// The first child element of `node` whose local name is one of `names` (namespace
/// prefixes ignored, so `<p:ISO5436_2>` and `<ISO5436_2>` are both found).
pub fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, names: &[&str]) -> Option<roxmltree::Node<'a, 'i>> {
    node.children().find(|c| c.is_element() && names.contains(&c.tag_name().name()))
}

/// Follow a path of child element names from `node`.
pub fn path<'a, 'i>(node: roxmltree::Node<'a, 'i>, names: &[&str]) -> Option<roxmltree::Node<'a, 'i>> {
    names.iter().try_fold(node, |n, name| child(n, &[name]))
}

/// The trimmed text of an element (all its text children, entities resolved).
pub fn text(node: roxmltree::Node<'_, '_>) -> String {
    node.children().filter(|c| c.is_text()).filter_map(|c| c.text()).collect::<String>().trim().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deep_nesting_is_refused_before_the_tree_is_built() {
        let deep = format!("{}{}", "<a>".repeat(1_000_000), "</a>".repeat(1_000_000));
        assert!(matches!(parse(&deep), Err(XmlError::TooDeep(_))));
        let ok = format!("{}{}", "<a>".repeat(60), "</a>".repeat(60));
        assert!(parse(&ok).is_ok());
    }

    #[test]
    fn entities_are_resolved_or_refused_never_dropped() {
        let d = parse("<r><w>&lt;640&gt;</w></r>").unwrap();
        assert_eq!(text(child(d.root_element(), &["w"]).unwrap()), "<640>");
        assert!(parse("<r><w>&lol9;640</w></r>").is_err());
        let bomb = "<?xml version=\"1.0\"?><!DOCTYPE l [<!ENTITY a \"aaaa\"><!ENTITY b \"&a;&a;\">]><r>&b;</r>";
        assert!(parse(bomb).is_err());
        let xxe = "<?xml version=\"1.0\"?><!DOCTYPE r [<!ENTITY x SYSTEM \"file:///etc/passwd\">]><r>&x;</r>";
        assert!(parse(xxe).is_err());
    }

    #[test]
    fn namespaced_elements_are_found_by_local_name() {
        let d = parse(
            "<p:ISO5436_2 xmlns:p=\"http://www.opengps.eu/2008/ISO5436_2\"><Record1><F>SUR</F></Record1></p:ISO5436_2>",
        )
        .unwrap();
        assert_eq!(d.root_element().tag_name().name(), "ISO5436_2");
        assert_eq!(text(path(d.root_element(), &["Record1", "F"]).unwrap()), "SUR");
    }
}
