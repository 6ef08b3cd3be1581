//! A finished mission's statistics and robots, read from the end of its MCAP file
//! without reading the rest: listing a directory of 1 GB missions must not read
//! gigabytes. The footer says where the summary offsets are; they say where the
//! statistics and the channels are, and only those groups are read. The summary's
//! chunk indexes, most of it (a thousand robots: ~10 kB a chunk, ten chunks a
//! second), are never read.

use mcap::records::{op, Record, Statistics};
use std::collections::BTreeSet;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The most read of any one part of the summary (a thousand robots' channels: ~0.3 MB).
const MAX_GROUP_BYTES: u64 = 16 << 20;
/// The footer record (opcode, length, two offsets, CRC) and the closing magic.
const FOOTER_AND_MAGIC: u64 = 1 + 8 + 8 + 8 + 4 + 8;

/// The statistics (if any) and the robot ids of the file's channels; `None` for a file
/// that does not end in a valid footer.
pub(super) fn read(path: &Path) -> Option<(Option<Statistics>, BTreeSet<String>)> {
    read_within(path, MAX_GROUP_BYTES)
}

fn read_within(
    path: &Path,
    max_group_bytes: u64,
) -> Option<(Option<Statistics>, BTreeSet<String>)> {
    let mut file = File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    if len < FOOTER_AND_MAGIC + 8 {
        return None;
    }
    let footer_at = len - FOOTER_AND_MAGIC;
    let footer = read_range(&mut file, footer_at, FOOTER_AND_MAGIC, FOOTER_AND_MAGIC)?;
    if footer[0] != op::FOOTER || &footer[29..] != mcap::MAGIC {
        return None;
    }
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().ok()?);
    let offsets_start = u64::from_le_bytes(footer[17..25].try_into().ok()?);
    if summary_start == 0 || summary_start > footer_at {
        return None;
    }
    // Where the groups this needs are: from the summary offsets, or, in a file written
    // without them, the whole summary.
    let mut groups = Vec::new();
    if offsets_start > summary_start && offsets_start <= footer_at {
        let offsets = read_range(
            &mut file,
            offsets_start,
            footer_at - offsets_start,
            max_group_bytes,
        )?;
        for record in mcap::read::LinearReader::sans_magic(&offsets) {
            if let Record::SummaryOffset(o) = record.ok()? {
                if o.group_opcode == op::STATISTICS || o.group_opcode == op::CHANNEL {
                    groups.push((o.group_start, o.group_length));
                }
            }
        }
    } else {
        groups.push((summary_start, footer_at - summary_start));
    }
    let mut stats = None;
    let mut robots = BTreeSet::new();
    for (start, length) in groups {
        if start < summary_start || start.checked_add(length)? > footer_at {
            return None;
        }
        let group = read_range(&mut file, start, length, max_group_bytes)?;
        for record in mcap::read::LinearReader::sans_magic(&group) {
            match record.ok()? {
                Record::Statistics(s) => stats = Some(s),
                Record::Channel(c) => robots.extend(c.metadata.get("robot_id").cloned()),
                _ => {}
            }
        }
    }
    Some((stats, robots))
}

/// `length` bytes at `start`, if no more than `max`.
fn read_range(file: &mut File, start: u64, length: u64, max: u64) -> Option<Vec<u8>> {
    if length > max {
        return None;
    }
    let mut bytes = vec![0u8; usize::try_from(length).ok()?];
    file.seek(SeekFrom::Start(start)).ok()?;
    file.read_exact(&mut bytes).ok()?;
    Some(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// A finished file of `robots` channels over `chunks` chunks.
    fn mission(path: &Path, robots: u16, chunks: u64) {
        let file = std::io::BufWriter::new(File::create(path).unwrap());
        let mut writer = mcap::WriteOptions::new().create(file).unwrap();
        let schema = writer.add_schema("s", "jsonschema", b"{}").unwrap();
        let channels: Vec<u16> = (0..robots)
            .map(|r| {
                let metadata = BTreeMap::from([("robot_id".to_owned(), format!("r{r}"))]);
                writer
                    .add_channel(schema, &format!("/robots/r{r}/state"), "json", &metadata)
                    .unwrap()
            })
            .collect();
        let mut sequence = 0;
        for chunk in 0..chunks {
            for &channel_id in &channels {
                sequence += 1;
                let header = mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time: 1_000 + chunk,
                    publish_time: chunk,
                };
                writer.write_to_known_channel(&header, b"{}").unwrap();
            }
            writer.flush().unwrap();
        }
        writer.finish().unwrap();
    }

    #[test]
    fn a_long_missions_statistics_and_robots_are_read_past_its_chunk_indexes() {
        let scratch = tempfile::tempdir().unwrap();
        let path = scratch.path().join("long.mcap");
        // 300 chunks of 100 robots: ~0.3 MB of chunk indexes, ~8 kB of channels.
        mission(&path, 100, 300);
        let whole_summary = {
            let len = std::fs::metadata(&path).unwrap().len();
            let mut file = File::open(&path).unwrap();
            let footer = read_range(&mut file, len - FOOTER_AND_MAGIC, 37, 37).unwrap();
            len - u64::from_le_bytes(footer[9..17].try_into().unwrap())
        };
        let bound = 64 * 1024;
        assert!(whole_summary > 4 * bound, "{whole_summary}");
        let (stats, robots) = read_within(&path, bound).expect("read within the bound");
        let stats = stats.unwrap();
        assert_eq!(stats.message_count, 30_000);
        assert_eq!(
            (stats.message_start_time, stats.message_end_time),
            (1_000, 1_299)
        );
        assert_eq!(robots.len(), 100);
        assert!(robots.contains("r0") && robots.contains("r99"));
    }

    #[test]
    fn files_that_do_not_end_in_a_footer_have_no_summary() {
        let scratch = tempfile::tempdir().unwrap();
        let path = scratch.path().join("m.mcap");
        mission(&path, 3, 2);
        let whole = std::fs::read(&path).unwrap();
        for cut in [0, 10, whole.len() / 2, whole.len() - 1] {
            std::fs::write(&path, &whole[..cut]).unwrap();
            assert!(read(&path).is_none(), "cut at {cut}");
        }
        // A footer pointing past itself.
        let mut forged = whole.clone();
        let at = forged.len() - FOOTER_AND_MAGIC as usize + 9;
        forged[at..at + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        std::fs::write(&path, &forged).unwrap();
        assert!(read(&path).is_none());
        std::fs::write(&path, &whole).unwrap();
        assert_eq!(read(&path).unwrap().1.len(), 3);
    }
}
