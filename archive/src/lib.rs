//! Submission archives: zip, tar.gz, or one bare posterior file. Unpacked in
//! memory within limits (entries, total decompressed size, name length), and
//! every name checked: no absolute paths, no `..`, no links. Pure: bytes in,
//! entries or a clear refusal out.

#![cfg_attr(test, allow(clippy::panic, clippy::unwrap_used))]

use std::io::Read;

/// How much an archive may hold.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub max_entries: usize,
    /// Sum of the decompressed sizes.
    pub max_total_bytes: u64,
    /// One file, decompressed.
    pub max_file_bytes: u64,
    pub max_name_len: usize,
}

impl Default for Limits {
    fn default() -> Self {
        // 512 MiB: below SQLite's largest blob (1e9 bytes), so whatever passes can be stored.
        Limits { max_entries: 10_000, max_total_bytes: 512 << 20, max_file_bytes: 256 << 20, max_name_len: 255 }
    }
}

/// One file of an archive.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// Relative, `/`-separated, without a leading `./`.
    pub path: String,
    pub content: Vec<u8>,
}

/// Why an archive was refused. Each message says what and where.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ArchiveError(pub String);

fn refuse(msg: impl Into<String>) -> ArchiveError {
    ArchiveError(msg.into())
}

/// What kind of upload this is, by its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Zip,
    TarGz,
    /// A single posterior file.
    Plain,
}

pub fn kind(bytes: &[u8]) -> Kind {
    if bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06") {
        Kind::Zip
    } else if bytes.starts_with(&[0x1f, 0x8b]) {
        Kind::TarGz
    } else {
        Kind::Plain
    }
}

/// A checked entry name: relative, no `..`, no empty or `.` components (but a
/// leading `./`), no control characters. A backslash is a separator, as
/// Windows's archivers write it, and the name is checked after it is one
/// (so `..\\x` is refused as `../x` is); the name returned has none.
fn checked_name(raw: &str, limits: &Limits) -> Result<String, ArchiveError> {
    let shown: String = raw.chars().take(80).flat_map(char::escape_debug).collect();
    if raw.len() > limits.max_name_len {
        return Err(refuse(format!("archive entry '{shown}...': name longer than {} bytes", limits.max_name_len)));
    }
    let raw = &raw.replace('\\', "/");
    if raw.starts_with('/') || raw.chars().any(char::is_control) || raw.contains(':') {
        return Err(refuse(format!("archive entry '{shown}': not a plain relative path")));
    }
    let name = raw.strip_prefix("./").unwrap_or(raw);
    let parts: Vec<&str> = name.split('/').collect();
    if parts.iter().any(|p| p.is_empty() || *p == "." || *p == "..") {
        return Err(refuse(format!("archive entry '{shown}': the path may not contain '..', '.' or empty parts")));
    }
    Ok(name.to_owned())
}

struct Budget<'l> {
    limits: &'l Limits,
    entries: usize,
    bytes: u64,
}

impl Budget<'_> {
    fn entry(&mut self) -> Result<(), ArchiveError> {
        self.entries += 1;
        if self.entries > self.limits.max_entries {
            return Err(refuse(format!("the archive has more than {} entries", self.limits.max_entries)));
        }
        Ok(())
    }

    /// Reads one entry, refusing as soon as the running total passes the limit
    /// (whatever sizes the headers claim).
    fn read(&mut self, name: &str, reader: impl Read) -> Result<Vec<u8>, ArchiveError> {
        let left = self.limits.max_total_bytes.saturating_sub(self.bytes).min(self.limits.max_file_bytes);
        let mut content = Vec::new();
        reader
            .take(left.saturating_add(1))
            .read_to_end(&mut content)
            .map_err(|e| refuse(format!("archive entry '{name}': cannot decompress: {e}")))?;
        if content.len() as u64 > self.limits.max_file_bytes {
            return Err(refuse(format!(
                "archive entry '{name}': decompresses to more than {} bytes (the limit for one file)",
                self.limits.max_file_bytes
            )));
        }
        self.bytes += content.len() as u64;
        if self.bytes > self.limits.max_total_bytes {
            return Err(refuse(format!("the archive decompresses to more than {} bytes", self.limits.max_total_bytes)));
        }
        Ok(content)
    }
}

/// Unpacks an upload. A plain file becomes one entry named `plain_name`.
pub fn unpack(bytes: &[u8], plain_name: &str, limits: &Limits) -> Result<Vec<Entry>, ArchiveError> {
    unpack_noted(bytes, plain_name, limits).map(|u| u.entries)
}

/// An unpacked upload, and what was tidied on the way.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Unpacked {
    pub entries: Vec<Entry>,
    /// The names of the entries that the archiver added ([`archiver_entry`]), left out.
    pub ignored: Vec<String>,
    /// The folder around every entry, taken away (`results/` of `results/a.g2o`).
    pub folder: Option<String>,
}

/// [`unpack`], saying what it tidied.
pub fn unpack_noted(bytes: &[u8], plain_name: &str, limits: &Limits) -> Result<Unpacked, ArchiveError> {
    let mut budget = Budget { limits, entries: 0, bytes: 0 };
    let mut entries = match kind(bytes) {
        Kind::Plain => {
            let max = limits.max_total_bytes.min(limits.max_file_bytes);
            if bytes.len() as u64 > max {
                return Err(refuse(format!("the file is larger than {max} bytes")));
            }
            let entries = vec![Entry { path: plain_name.to_owned(), content: bytes.to_vec() }];
            return Ok(Unpacked { entries, ignored: Vec::new(), folder: None });
        }
        Kind::Zip => unzip(bytes, &mut budget)?,
        Kind::TarGz => untar(bytes, &mut budget)?,
    };
    let (litter, kept): (Vec<Entry>, Vec<Entry>) = entries.drain(..).partition(|e| archiver_entry(&e.path));
    entries = kept;
    let mut ignored: Vec<String> = litter.into_iter().map(|e| e.path).collect();
    ignored.sort();
    if entries.is_empty() {
        return Err(refuse("the archive holds no files"));
    }
    let folder = strip_common_folder(&mut entries);
    entries.sort_by(|a, b| a.path.cmp(&b.path));
    if let Some(w) = entries.windows(2).find(|w| w[0].path == w[1].path) {
        return Err(refuse(format!("archive entry '{}' appears twice", w[0].path)));
    }
    Ok(Unpacked { entries, ignored, folder })
}

/// Whether an entry is one that an archiver adds on its own, nobody's
/// results: macOS's resource forks (`__MACOSX/`, `._name`) and folder
/// settings (`.DS_Store`), Windows's thumbnails and folder settings.
pub fn archiver_entry(path: &str) -> bool {
    let name = path.rsplit('/').next().unwrap_or(path);
    path.split('/').any(|part| part == "__MACOSX")
        || name.starts_with("._")
        || [".DS_Store", "Thumbs.db", "desktop.ini"].contains(&name)
}

fn unzip(bytes: &[u8], budget: &mut Budget<'_>) -> Result<Vec<Entry>, ArchiveError> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| refuse(format!("not a readable zip archive: {e}")))?;
    if zip.len() > budget.limits.max_entries {
        return Err(refuse(format!("the archive has more than {} entries", budget.limits.max_entries)));
    }
    let mut out = Vec::new();
    for i in 0..zip.len() {
        let file = zip.by_index(i).map_err(|e| refuse(format!("zip entry {i}: {e}")))?;
        let raw = String::from_utf8_lossy(file.name_raw()).into_owned();
        if file.is_dir() {
            continue;
        }
        budget.entry()?;
        let path = checked_name(&raw, budget.limits)?;
        if file.is_symlink() {
            return Err(refuse(format!("archive entry '{path}': links are not accepted")));
        }
        let content = budget.read(&path, file)?;
        out.push(Entry { path, content });
    }
    Ok(out)
}

/// The largest PAX extended header read (it names one entry's path; more is
/// no honest archive).
const MAX_PAX_BYTES: u64 = 64 << 10;

fn untar(bytes: &[u8], budget: &mut Budget<'_>) -> Result<Vec<Entry>, ArchiveError> {
    // The tar reader would read a GNU long name or a PAX record whole, before
    // the budget sees it (a 300 KiB upload can claim a 300 MiB name). So the
    // entries are read raw, and those headers here: each refused by its
    // declared size, before a byte of it is read. The decompressed stream is
    // capped as well, headers included.
    let cap = budget.limits.max_total_bytes.saturating_add(512 * 3 * budget.limits.max_entries as u64 + (1 << 20));
    let gz = flate2::read::GzDecoder::new(bytes).take(cap);
    let mut tar = tar::Archive::new(gz);
    let mut out = Vec::new();
    let entries = tar.entries().map_err(|e| refuse(format!("not a readable tar.gz archive: {e}")))?.raw(true);
    let unreadable = |e: std::io::Error| {
        refuse(format!(
            "not a readable tar.gz archive, or it decompresses to more than {} bytes: {e}",
            budget.limits.max_total_bytes
        ))
    };
    // The name a GNU long-name or PAX header gave the next entry.
    let mut next_name: Option<String> = None;
    for entry in entries {
        let mut entry = entry.map_err(unreadable)?;
        let kind = entry.header().entry_type();
        let declared = entry.header().size().map_err(unreadable)?;
        if kind.is_gnu_longname() || kind.is_pax_local_extensions() || kind.is_pax_global_extensions() {
            let max = if kind.is_gnu_longname() { budget.limits.max_name_len as u64 + 1 } else { MAX_PAX_BYTES };
            if declared > max {
                return Err(refuse(format!(
                    "archive header of {declared} bytes (a long name or PAX record): longer than {max} bytes"
                )));
            }
            let mut header = Vec::new();
            (&mut entry).take(max).read_to_end(&mut header).map_err(unreadable)?;
            if kind.is_gnu_longname() {
                // The name ends at its NUL.
                let name = header.split(|&b| b == 0).next().unwrap_or_default();
                next_name = Some(String::from_utf8_lossy(name).into_owned());
            } else if kind.is_pax_local_extensions() {
                for ext in tar::PaxExtensions::new(&header) {
                    let ext = ext.map_err(unreadable)?;
                    match ext.key_bytes() {
                        b"path" => next_name = Some(String::from_utf8_lossy(ext.value_bytes()).into_owned()),
                        // A size beyond the header's 8 GiB: no posterior is that large.
                        b"size" => return Err(refuse("archive entry with a PAX size record: not accepted")),
                        _ => {}
                    }
                }
            }
            continue;
        }
        let raw = next_name.take().unwrap_or_else(|| String::from_utf8_lossy(&entry.path_bytes()).into_owned());
        if kind.is_dir() {
            continue;
        }
        budget.entry()?;
        let path = checked_name(&raw, budget.limits)?;
        if !kind.is_file() {
            return Err(refuse(format!(
                "archive entry '{path}': only regular files are accepted (no links or devices)"
            )));
        }
        let content = budget.read(&path, entry)?;
        out.push(Entry { path, content });
    }
    Ok(out)
}

/// "results/a.g2o, results/b.g2o" becomes "a.g2o, b.g2o": archives made by
/// zipping a folder are common. Returns the folder taken away.
fn strip_common_folder(entries: &mut [Entry]) -> Option<String> {
    let first = entries.first()?;
    let (folder, _) = first.path.split_once('/')?;
    let prefix = format!("{folder}/");
    // The folder must not itself be a dataset's trace folder.
    if folder.ends_with(".trace") || !entries.iter().all(|e| e.path.starts_with(&prefix)) {
        return None;
    }
    for e in entries.iter_mut() {
        e.path = e.path[prefix.len()..].to_owned();
    }
    Some(prefix)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn zip_of(files: &[(&str, &[u8])]) -> Vec<u8> {
        let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        for (name, content) in files {
            w.start_file(*name, zip::write::SimpleFileOptions::default()).unwrap();
            w.write_all(content).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    fn targz_of(files: &[(&str, &[u8])]) -> Vec<u8> {
        let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        let mut t = tar::Builder::new(gz);
        for (name, content) in files {
            let mut h = tar::Header::new_gnu();
            h.set_size(content.len() as u64);
            h.set_mode(0o644);
            h.set_cksum();
            t.append_data(&mut h, name, *content).unwrap();
        }
        t.into_inner().unwrap().finish().unwrap()
    }

    #[test]
    fn zip_and_tar_gz_give_the_same_entries() {
        let files: &[(&str, &[u8])] = &[("b.g2o", b"VERTEX_SE2 0 0 0 0\n"), ("a.g2o", b"x")];
        let z = unpack(&zip_of(files), "x.g2o", &Limits::default()).unwrap();
        let t = unpack(&targz_of(files), "x.g2o", &Limits::default()).unwrap();
        assert_eq!(z, t);
        assert_eq!(z[0].path, "a.g2o");
        assert_eq!(z[1].content, b"VERTEX_SE2 0 0 0 0\n");
    }

    #[test]
    fn a_plain_file_is_one_entry() {
        let e = unpack(b"VERTEX_SE2 0 0 0 0\n", "only.g2o", &Limits::default()).unwrap();
        assert_eq!(e, vec![Entry { path: "only.g2o".into(), content: b"VERTEX_SE2 0 0 0 0\n".to_vec() }]);
    }

    #[test]
    fn archivers_own_entries_are_left_out_before_the_folder_is_stripped() {
        let zip = zip_of(&[
            ("results/a.g2o", b"1"),
            ("results/.DS_Store", b"x"),
            ("__MACOSX/results/._a.g2o", b"x"),
            ("results\\Thumbs.db", b"x"),
        ]);
        let u = unpack_noted(&zip, "", &Limits::default()).unwrap();
        assert_eq!(u.entries, vec![Entry { path: "a.g2o".into(), content: b"1".to_vec() }]);
        assert_eq!(u.ignored, ["__MACOSX/results/._a.g2o", "results/.DS_Store", "results/Thumbs.db"]);
        assert_eq!(u.folder.as_deref(), Some("results/"));
        let err = unpack(&zip_of(&[(".DS_Store", b"x")]), "", &Limits::default()).unwrap_err();
        assert!(err.0.contains("holds no files"), "{err}");
    }

    #[test]
    fn a_common_folder_is_stripped() {
        let e = unpack(&zip_of(&[("out/a.g2o", b"1"), ("out/b.trace/x.g2o", b"2")]), "", &Limits::default()).unwrap();
        assert_eq!(e.iter().map(|e| e.path.as_str()).collect::<Vec<_>>(), ["a.g2o", "b.trace/x.g2o"]);
    }

    #[test]
    fn traversal_and_absolute_names_are_refused() {
        for bad in ["../a.g2o", "x/../../a.g2o", "/etc/passwd", "a//b.g2o", "C:\\a.g2o", "..\\a.g2o", "\\etc\\x"] {
            let err = unpack(&zip_of(&[(bad, b"1")]), "", &Limits::default()).unwrap_err();
            assert!(err.0.contains("archive entry"), "{bad}: {err}");
        }
        // The tar builder refuses to write '..' itself; write the header by hand.
        let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        let mut t = tar::Builder::new(gz);
        let mut h = tar::Header::new_old();
        h.as_old_mut().name[..9].copy_from_slice(b"../x.g2o\0");
        h.set_size(1);
        h.set_cksum();
        t.append(&h, &b"1"[..]).unwrap();
        let bytes = t.into_inner().unwrap().finish().unwrap();
        let err = unpack(&bytes, "", &Limits::default()).unwrap_err();
        assert!(err.0.contains(".."), "{err}");
    }

    #[test]
    fn links_are_refused() {
        let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        let mut t = tar::Builder::new(gz);
        let mut h = tar::Header::new_gnu();
        h.set_entry_type(tar::EntryType::Symlink);
        h.set_size(0);
        t.append_link(&mut h, "a.g2o", "/etc/passwd").unwrap();
        let bytes = t.into_inner().unwrap().finish().unwrap();
        let err = unpack(&bytes, "", &Limits::default()).unwrap_err();
        assert!(err.0.contains("only regular files"), "{err}");
    }

    #[test]
    fn limits_hold_whatever_the_headers_say() {
        let big = vec![b'0'; 10_000];
        let limits = Limits { max_total_bytes: 5_000, ..Limits::default() };
        let err = unpack(&zip_of(&[("a.g2o", &big)]), "", &limits).unwrap_err();
        assert!(err.0.contains("more than 5000 bytes"), "{err}");
        let err = unpack(&targz_of(&[("a.g2o", &big)]), "", &limits).unwrap_err();
        assert!(err.0.contains("more than 5000 bytes"), "{err}");
        let many: Vec<(String, Vec<u8>)> = (0..5).map(|i| (format!("{i}.g2o"), vec![])).collect();
        let refs: Vec<(&str, &[u8])> = many.iter().map(|(n, c)| (n.as_str(), c.as_slice())).collect();
        let err = unpack(&zip_of(&refs), "", &Limits { max_entries: 4, ..Limits::default() }).unwrap_err();
        assert!(err.0.contains("more than 4 entries"), "{err}");
    }

    #[test]
    fn garbage_that_looks_like_an_archive_is_refused_cleanly() {
        let err = unpack(b"PK\x03\x04garbage", "", &Limits::default()).unwrap_err();
        assert!(err.0.contains("zip"), "{err}");
        let err = unpack(&[0x1f, 0x8b, 1, 2, 3], "", &Limits::default()).unwrap_err();
        assert!(err.0.contains("tar.gz"), "{err}");
    }

    #[test]
    fn a_huge_long_name_header_is_refused_without_reading_it_whole() {
        // A GNU long-name entry that claims 64 MiB (all zeros, so it compresses to little).
        let mut raw = Vec::new();
        let mut h = tar::Header::new_gnu();
        h.set_entry_type(tar::EntryType::GNULongName);
        h.set_size(64 << 20);
        h.set_cksum();
        raw.extend_from_slice(h.as_bytes());
        raw.resize(raw.len() + (64 << 20), 0);
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&raw).unwrap();
        let bytes = gz.finish().unwrap();
        let limits = Limits { max_total_bytes: 1 << 20, max_entries: 10, ..Limits::default() };
        let err = unpack(&bytes, "", &limits).unwrap_err();
        assert!(err.0.contains("longer than 256 bytes"), "{err}");
        // With the default limits too: refused by its declared size, not after reading 64 MiB.
        let err = unpack(&bytes, "", &Limits::default()).unwrap_err();
        assert!(err.0.contains("a long name or PAX record"), "{err}");
    }

    #[test]
    fn long_names_and_pax_paths_still_name_their_entries() {
        // The tar builder writes a GNU long-name header for a path over 100 bytes.
        let long = format!("{}/a.g2o", "d".repeat(120));
        let e = unpack(&targz_of(&[(long.as_str(), b"x")]), "", &Limits::default()).unwrap();
        assert_eq!(e, vec![Entry { path: "a.g2o".into(), content: b"x".to_vec() }], "the common folder is stripped");
        let too_long = "n".repeat(300);
        let err = unpack(&targz_of(&[(too_long.as_str(), b"x")]), "", &Limits::default()).unwrap_err();
        assert!(err.0.contains("longer than"), "{err}");
        // A PAX record naming the entry.
        let mut t = tar::Builder::new(Vec::new());
        t.append_pax_extensions([("path", b"from-pax.g2o".as_slice())]).unwrap();
        let mut h = tar::Header::new_ustar();
        h.set_size(1);
        h.set_mode(0o644);
        h.set_path("ignored.g2o").unwrap();
        h.set_cksum();
        t.append(&h, b"y".as_slice()).unwrap();
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&t.into_inner().unwrap()).unwrap();
        let e = unpack(&gz.finish().unwrap(), "", &Limits::default()).unwrap();
        assert_eq!(e, vec![Entry { path: "from-pax.g2o".into(), content: b"y".to_vec() }]);
    }

    #[test]
    fn duplicates_are_refused() {
        let err = unpack(&targz_of(&[("a.g2o", b"1"), ("./a.g2o", b"2")]), "", &Limits::default()).unwrap_err();
        assert!(err.0.contains("twice"), "{err}");
    }
}
