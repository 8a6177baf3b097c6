//! Characters refused in the texts people give (method names, descriptions,
//! citations, labels): NUL, which PostgreSQL's text cannot hold, and the
//! bidirectional controls, which make a text show other than it reads (a
//! U+202E turns what follows around, so "gpj.exe" can show as "exe.jpg").

/// The first refused character of `text`, described for a message.
pub fn refused_char(text: &str) -> Option<String> {
    text.chars().find(|&c| refused(c)).map(|c| match c {
        '\0' => "a NUL character (\\u0000)".to_owned(),
        c => format!("the bidirectional control U+{:04X}", u32::from(c)),
    })
}

/// Whether `c` is refused.
pub fn refused(c: char) -> bool {
    matches!(c, '\0' | '\u{061C}' | '\u{200E}' | '\u{200F}' | '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nul_and_bidi_controls_are_refused() {
        assert_eq!(refused_char("plain text, é, 中文"), None);
        assert_eq!(refused_char("a\0b").as_deref(), Some("a NUL character (\\u0000)"));
        assert_eq!(refused_char("gn\u{202E}txt.exe").as_deref(), Some("the bidirectional control U+202E"));
        assert!(refused('\u{2066}') && refused('\u{200F}') && !refused('\u{200D}'));
    }
}
