//! A mission's label: what an operator calls it (`POST /missions {"label": "gravel"}`),
//! as `ros2 bag record -o` names a bag. It is carried in the mission's file names,
//! `mission-YYYYMMDDTHHMMSSZ-mmm-gravel.mcap`, every file of a split mission alike, so
//! that a listing, a download and `ls` all show it, and the names still sort by start.

/// The longest label, in characters (each one byte: they are ASCII).
pub const MAX_LABEL_CHARS: usize = 64;

/// A label fit to go into a file name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MissionLabel(String);

/// Why a text is no label.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LabelError {
    #[error("must be 1 to {MAX_LABEL_CHARS} characters, got {0}")]
    Length(usize),
    #[error("may hold only ASCII letters, digits, '-' and '_' (it names the mission's files), got {0:?}")]
    Character(char),
}

impl MissionLabel {
    pub fn parse(text: &str) -> Result<MissionLabel, LabelError> {
        let chars = text.chars().count();
        if chars == 0 || chars > MAX_LABEL_CHARS {
            return Err(LabelError::Length(chars));
        }
        if let Some(bad) = text.chars().find(|c| !allowed(*c)) {
            return Err(LabelError::Character(bad));
        }
        Ok(MissionLabel(text.to_owned()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

fn allowed(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '-' || c == '_'
}

/// The name of a new mission file started at `stamp` (`YYYYMMDDTHHMMSSZ`), `sequence`
/// being its milliseconds (or, on a clash, a count).
pub(super) fn file_name(stamp: &str, sequence: &str, label: Option<&MissionLabel>) -> String {
    match label {
        Some(label) => format!("mission-{stamp}-{sequence}-{}.mcap", label.as_str()),
        None => format!("mission-{stamp}-{sequence}.mcap"),
    }
}

/// The label in a mission file's name, if the station gave it one: `None` for an
/// unlabelled mission and for a file the station did not name.
pub fn label_of(file_name: &str) -> Option<&str> {
    let rest = file_name.strip_prefix("mission-")?.strip_suffix(".mcap")?;
    let (stamp, rest) = rest.split_at_checked(16)?;
    let stamp_shaped = stamp.char_indices().all(|(i, c)| match i {
        8 => c == 'T',
        15 => c == 'Z',
        _ => c.is_ascii_digit(),
    });
    let rest = rest.strip_prefix('-').filter(|_| stamp_shaped)?;
    let sequence_ends = rest.find(|c: char| !c.is_ascii_digit())?;
    let label = rest[sequence_ends..].strip_prefix('-')?;
    (sequence_ends > 0 && MissionLabel::parse(label).is_ok()).then_some(label)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_label_names_files_and_is_read_back_from_them() {
        let label = MissionLabel::parse("gravel-run_3").unwrap();
        for sequence in ["042", "2"] {
            let name = file_name("20261225T144402Z", sequence, Some(&label));
            assert_eq!(
                name,
                format!("mission-20261225T144402Z-{sequence}-gravel-run_3.mcap")
            );
            assert_eq!(label_of(&name), Some("gravel-run_3"));
        }
        let unlabelled = file_name("20261225T144402Z", "042", None);
        assert_eq!(unlabelled, "mission-20261225T144402Z-042.mcap");
        assert_eq!(label_of(&unlabelled), None);
    }

    #[test]
    fn a_label_that_would_not_make_a_plain_file_name_is_refused() {
        assert_eq!(MissionLabel::parse(""), Err(LabelError::Length(0)));
        let long = "a".repeat(MAX_LABEL_CHARS + 1);
        assert_eq!(MissionLabel::parse(&long), Err(LabelError::Length(65)));
        assert!(MissionLabel::parse(&long[1..]).is_ok());
        for (text, bad) in [
            ("../etc", '.'),
            ("a/b", '/'),
            ("gravel run", ' '),
            ("kiesweg-ü", 'ü'),
            ("x\n", '\n'),
        ] {
            assert_eq!(
                MissionLabel::parse(text),
                Err(LabelError::Character(bad)),
                "{text:?}"
            );
        }
        let message = MissionLabel::parse("gravel run").unwrap_err().to_string();
        assert!(message.contains("got ' '"), "{message}");
    }

    #[test]
    fn only_a_name_the_station_made_has_a_label() {
        for name in [
            "mission-20261225T144402Z-042.mcap",
            "mission-20261225T144402Z-gravel.mcap",
            "mission-2026122XT144402Z-042-gravel.mcap",
            "mission-20261225T144402Z-042-.mcap",
            "mission-20261225T144402Z-042-a.b.mcap",
            "trip-20261225T144402Z-042-gravel.mcap",
            "mission-20261225T144402Z-042-gravel.mcap.truncated",
            "mission-2026.mcap",
        ] {
            assert_eq!(label_of(name), None, "{name}");
        }
    }
}
