//! Text for XML files: attribute- and element-safe.

/// `text` with XML's special characters escaped (attribute-safe).
pub(super) fn escaped(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if c.is_control() => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// One element type of an XML schema as our files use it: its name, its
/// children in the order its `xsd:sequence` allows them, and which of them
/// it requires.
#[cfg(test)]
pub(super) type Sequence = (&'static str, &'static [&'static str], &'static [&'static str]);

/// Where `doc` breaks the `rules` of its schema: a child that is not a
/// member of its parent's sequence, one out of the sequence's order, a
/// required one missing, an element in another namespace than `namespace`.
#[cfg(test)]
pub(super) fn sequence_violations(doc: &roxmltree::Document<'_>, namespace: &str, rules: &[Sequence]) -> Vec<String> {
    let mut out = Vec::new();
    for node in doc.descendants().filter(roxmltree::Node::is_element) {
        let name = node.tag_name().name();
        if node.tag_name().namespace() != Some(namespace) {
            out.push(format!("<{name}> is not in {namespace}"));
        }
        let Some((_, order, required)) = rules.iter().find(|r| r.0 == name) else { continue };
        let mut at = 0;
        for child in node.children().filter(roxmltree::Node::is_element) {
            let child_name = child.tag_name().name();
            match order.iter().position(|o| *o == child_name) {
                Some(k) if k >= at => at = k,
                Some(_) => out.push(format!("<{name}>: <{child_name}> out of the schema's order")),
                None => out.push(format!("<{name}>: <{child_name}> is not one of its members")),
            }
        }
        for member in *required {
            if !node.children().any(|c| c.has_tag_name(*member)) {
                out.push(format!("<{name}> lacks its required <{member}>"));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checker_finds_order_membership_namespace_and_required_members() {
        const RULES: &[Sequence] = &[("a", &["b", "c", "d"], &["c"]), ("d", &["e"], &["e"])];
        let good = roxmltree::Document::parse(r#"<a xmlns="urn:x"><b/><b/><c/><d><e/></d></a>"#).unwrap();
        assert_eq!(sequence_violations(&good, "urn:x", RULES), Vec::<String>::new());
        let bad = roxmltree::Document::parse(r#"<a xmlns="urn:x"><c/><b/><f/><d/><g xmlns="urn:y"/></a>"#).unwrap();
        let found = sequence_violations(&bad, "urn:x", RULES);
        assert_eq!(
            found,
            [
                "<a>: <b> out of the schema's order",
                "<a>: <f> is not one of its members",
                "<a>: <g> is not one of its members",
                "<d> lacks its required <e>",
                "<g> is not in urn:x"
            ],
            "{found:?}"
        );
    }
}
