//! Submission archives: `unpack` on any bytes, as zip, tar.gz or a bare
//! file. Nothing panics; what unpacks keeps the limits (entries, total and
//! per-file size) and holds only checked names: relative, no `..`, no
//! backslashes, no duplicates.

#![no_main]

use libfuzzer_sys::fuzz_target;
use mapbench_archive::{Limits, unpack};

fuzz_target!(|data: &[u8]| {
    // Small limits, so that the fuzzer reaches them.
    let limits = Limits { max_entries: 16, max_total_bytes: 1 << 16, max_file_bytes: 1 << 15, max_name_len: 64 };
    match unpack(data, "only.g2o", &limits) {
        Ok(entries) => {
            assert!(!entries.is_empty() && entries.len() <= limits.max_entries);
            let total: usize = entries.iter().map(|e| e.content.len()).sum();
            assert!(total as u64 <= limits.max_total_bytes);
            for e in &entries {
                assert!(e.content.len() as u64 <= limits.max_file_bytes, "{}", e.path);
                assert!(!e.path.is_empty() && !e.path.starts_with('/'), "{}", e.path);
                assert!(e.path.split('/').all(|p| !p.is_empty() && p != "." && p != ".."), "{}", e.path);
                assert!(!e.path.contains('\\') && !e.path.chars().any(char::is_control), "{:?}", e.path);
            }
            assert!(entries.windows(2).all(|w| w[0].path < w[1].path), "sorted, no name twice");
        }
        Err(e) => assert!(!e.0.trim().is_empty(), "a refusal says why"),
    }
});
