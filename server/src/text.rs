//! Characters refused in the texts people give (method names, descriptions,
//! citations, labels): NUL, which PostgreSQL's text cannot hold, and the
//! bidirectional controls, which make a text show other than it reads (a
//! U+202E turns what follows around, so "gpj.exe" can show as "exe.jpg").
//! And how user input and numbers are written back into messages and pages.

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

/// At most 80 characters of user input, for a message.
pub fn clip(s: &str) -> String {
    const MAX: usize = 80;
    match s.char_indices().nth(MAX) {
        Some((i, _)) => format!("{}...", &s[..i]),
        None => s.to_owned(),
    }
}

/// What a page shows where there is no value.
pub const NONE: &str = "—";

/// A number with 6 significant digits, plainly written where that is short
/// (1e-4 <= |v| < 1e6) and in scientific notation otherwise.
pub fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        return NONE.to_owned();
    }
    if v == 0.0 {
        return "0".to_owned();
    }
    let a = v.abs();
    if (1e-4..1e6).contains(&a) {
        // Digits after the point for 6 significant digits.
        let exponent = a.log10().floor() as i32;
        let decimals = (5 - exponent).max(0) as usize;
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_owned() } else { s };
        // Rounding can carry to 1e6 (999999.7): fall through to scientific then.
        if s.trim_start_matches('-').split('.').next().is_some_and(|int| int.len() <= 6) {
            return s;
        }
    }
    let s = format!("{v:.5e}");
    match s.split_once('e') {
        Some((mantissa, exp)) => {
            let mantissa =
                if mantissa.contains('.') { mantissa.trim_end_matches('0').trim_end_matches('.') } else { mantissa };
            format!("{mantissa}e{exp}")
        }
        None => s,
    }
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

    #[test]
    fn numbers_have_six_significant_digits() {
        assert_eq!(fmt_num(9035.64931507507), "9035.65");
        assert_eq!(fmt_num(1.0), "1");
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(-2.5), "-2.5");
        assert_eq!(fmt_num(0.000123456789), "0.000123457");
        assert_eq!(fmt_num(123456.4), "123456");
        assert_eq!(fmt_num(999999.7), "1e6");
        assert_eq!(fmt_num(1234567.8), "1.23457e6");
        assert_eq!(fmt_num(1.5e-9), "1.5e-9");
        assert_eq!(fmt_num(f64::NAN), NONE);
    }
}
