//! Names users give (dataset names, column names): length limits, printable characters, and
//! bounded excerpts of untrusted text for error messages.

/// A generous default for the length of a dataset or column name, in characters.
pub const DEFAULT_MAX_NAME_CHARS: usize = 256;

/// How much of an untrusted value an error message quotes, in characters.
pub const EXCERPT_CHARS: usize = 40;

/// Why a name was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NameProblem {
    Empty,
    TooLong {
        chars: usize,
        max: usize,
    },
    /// An invisible or control character at this 1-based character position.
    Unprintable {
        ch: char,
        position: usize,
    },
}

impl std::fmt::Display for NameProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NameProblem::Empty => write!(f, "the name is empty"),
            NameProblem::TooLong { chars, max } => {
                write!(f, "the name has {chars} characters, the limit is {max}")
            }
            NameProblem::Unprintable { ch, position } => write!(
                f,
                "the name has the unprintable character {} at position {position}",
                ch.escape_unicode()
            ),
        }
    }
}

/// Control characters, and the format characters that hide or reorder text (bidirectional
/// overrides such as U+202E, zero-width characters, the byte-order mark U+FEFF, line and
/// paragraph separators, tag characters), plus the noncharacters U+FFFE and U+FFFF.
pub fn is_unprintable(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{00AD}'
                | '\u{034F}'
                | '\u{061C}'
                | '\u{115F}'
                | '\u{1160}'
                | '\u{17B4}'
                | '\u{17B5}'
                | '\u{180B}'..='\u{180F}'
                | '\u{200B}'..='\u{200F}'
                | '\u{2028}'..='\u{202E}'
                | '\u{2060}'..='\u{206F}'
                | '\u{3164}'
                | '\u{FE00}'..='\u{FE0F}'
                | '\u{FEFF}'
                | '\u{FFA0}'
                | '\u{FFF0}'..='\u{FFFB}'
                | '\u{FFFE}'
                | '\u{FFFF}'
                | '\u{E0000}'..='\u{E0FFF}'
        )
}

/// Checks a name: not empty (after trimming), at most `max_chars` characters, every
/// character printable.
pub fn check(name: &str, max_chars: usize) -> Result<(), NameProblem> {
    if name.trim().is_empty() {
        return Err(NameProblem::Empty);
    }
    let mut chars = 0usize;
    for (i, ch) in name.chars().enumerate() {
        if is_unprintable(ch) {
            return Err(NameProblem::Unprintable {
                ch,
                position: i + 1,
            });
        }
        chars += 1;
    }
    if chars > max_chars {
        return Err(NameProblem::TooLong {
            chars,
            max: max_chars,
        });
    }
    Ok(())
}

/// At most [`EXCERPT_CHARS`] characters of `s` for an error message, unprintable characters
/// escaped, with `…` and the full length when cut: a 10 MB cell never makes a 10 MB error.
pub fn excerpt(s: &str) -> String {
    let mut out = String::new();
    let mut chars = s.chars();
    for ch in chars.by_ref().take(EXCERPT_CHARS) {
        if is_unprintable(ch) {
            out.extend(ch.escape_unicode());
        } else {
            out.push(ch);
        }
    }
    if chars.next().is_some() {
        out.push_str(&format!("… ({} bytes)", s.len()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_invisible_and_overlong_names() {
        assert_eq!(check("p_2", 10), Ok(()));
        assert_eq!(check("Prüfstand 3 – Lauf", 64), Ok(()));
        assert_eq!(check("  ", 10), Err(NameProblem::Empty));
        for bad in ["a\0b", "a\nb", "ab\u{202e}", "\u{feff}x", "x\u{200b}"] {
            assert!(
                matches!(check(bad, 10), Err(NameProblem::Unprintable { .. })),
                "{bad:?}"
            );
        }
        assert_eq!(
            check("abcdef", 5),
            Err(NameProblem::TooLong { chars: 6, max: 5 })
        );
    }

    #[test]
    fn excerpts_are_bounded_and_escaped() {
        assert_eq!(excerpt("1,2"), "1,2");
        let long = "x".repeat(10_000_000);
        let e = excerpt(&long);
        assert!(e.len() < 80, "{e}");
        assert!(e.ends_with("… (10000000 bytes)"));
        assert_eq!(excerpt("a\u{202e}b"), "a\\u{202e}b");
    }
}
