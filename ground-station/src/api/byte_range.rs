//! One `Range: bytes=…` of a download (RFC 9110 §14), so that a mission cut off on a
//! field link resumes where it stopped (`curl -C -`, `wget -c`) instead of starting
//! again. One range only: a request for several (`bytes=0-9,20-29`) is answered with the
//! whole file, as the RFC lets a server do, and so is a header that is not a byte range.

/// What a `Range` header asks of a file of `len` bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wanted {
    /// The whole file (no header, or one this server answers whole).
    Whole,
    /// Bytes `first..=last`, within the file.
    Part { first: u64, last: u64 },
    /// Nothing of the file: the range begins past its end (416).
    Unsatisfiable,
}

/// The part of a file of `len` bytes that the `Range` header value `range` asks for.
pub fn wanted(range: Option<&str>, len: u64) -> Wanted {
    let Some(spec) = range.and_then(|r| r.trim().strip_prefix("bytes=")) else {
        return Wanted::Whole;
    };
    if spec.contains(',') {
        return Wanted::Whole;
    }
    let Some((first, last)) = spec.trim().split_once('-') else {
        return Wanted::Whole;
    };
    let number = |text: &str| {
        (!text.is_empty() && text.bytes().all(|b| b.is_ascii_digit()))
            .then(|| text.parse::<u64>().ok())
            .flatten()
    };
    match (first, last) {
        // The last N bytes.
        ("", n) => match number(n) {
            Some(0) => Wanted::Unsatisfiable,
            Some(_) if len == 0 => Wanted::Unsatisfiable,
            Some(n) => Wanted::Part {
                first: len - n.min(len),
                last: len - 1,
            },
            None => Wanted::Whole,
        },
        (a, b) => {
            let Some(first) = number(a) else {
                return Wanted::Whole;
            };
            let last = match b {
                "" => None,
                b => match number(b) {
                    Some(last) if last >= first => Some(last),
                    // `bytes=9-3`, or not a number: not a range this server reads.
                    _ => return Wanted::Whole,
                },
            };
            if first >= len {
                return Wanted::Unsatisfiable;
            }
            Wanted::Part {
                first,
                last: last.map_or(len - 1, |last| last.min(len - 1)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_within_the_file_is_that_part() {
        assert_eq!(
            wanted(Some("bytes=10-19"), 100),
            Wanted::Part {
                first: 10,
                last: 19
            }
        );
        assert_eq!(
            wanted(Some("bytes=90-"), 100),
            Wanted::Part {
                first: 90,
                last: 99
            }
        );
        assert_eq!(
            wanted(Some("bytes=0-0"), 100),
            Wanted::Part { first: 0, last: 0 }
        );
    }

    #[test]
    fn a_range_past_the_end_is_cut_to_it_and_the_last_bytes_are_counted_back() {
        assert_eq!(
            wanted(Some("bytes=95-500"), 100),
            Wanted::Part {
                first: 95,
                last: 99
            }
        );
        assert_eq!(
            wanted(Some("bytes=-5"), 100),
            Wanted::Part {
                first: 95,
                last: 99
            }
        );
        assert_eq!(
            wanted(Some("bytes=-500"), 100),
            Wanted::Part { first: 0, last: 99 }
        );
    }

    #[test]
    fn a_range_that_begins_past_the_end_or_asks_for_nothing_is_unsatisfiable() {
        for range in ["bytes=100-", "bytes=100-200", "bytes=-0"] {
            assert_eq!(wanted(Some(range), 100), Wanted::Unsatisfiable, "{range}");
        }
        assert_eq!(wanted(Some("bytes=-5"), 0), Wanted::Unsatisfiable);
        assert_eq!(wanted(Some("bytes=0-"), 0), Wanted::Unsatisfiable);
    }

    #[test]
    fn what_is_not_one_byte_range_gets_the_whole_file() {
        for range in [
            None,
            Some("items=0-5"),
            Some("bytes=0-9,20-29"),
            Some("bytes=9-3"),
            Some("bytes=a-b"),
            Some("bytes=-"),
            Some("bytes=+1-5"),
            Some("bytes=1-5x"),
            Some("bytes=99999999999999999999999-"),
        ] {
            assert_eq!(wanted(range, 100), Wanted::Whole, "{range:?}");
        }
    }
}
