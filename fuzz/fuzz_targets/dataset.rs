//! Fuzz the dataset loader on the bytes of both files: the metadata JSON and the npz.
//!
//! Input: one flag byte, a little-endian u16 length `n`, `n` bytes of metadata JSON, then
//! the npz bytes. With flag bit 0 set, the metadata's `npz_bytes` and `npz_crc32` are
//! rewritten to match the npz part first, so mutations reach the zip and npy parsing and the
//! consistency checks instead of stopping at the checksum. Whatever the bytes, loading returns
//! a dataset or an error, never panics, and a dataset it returns is consistent.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let [flags, a, b, rest @ ..] = data else {
        return;
    };
    let n = (u16::from_le_bytes([*a, *b]) as usize).min(rest.len());
    let (json, npz) = rest.split_at(n);
    let mut json = json.to_vec();
    if flags & 1 == 1 {
        if let Ok(serde_json::Value::Object(mut m)) = serde_json::from_slice(&json) {
            m.insert("npz_bytes".into(), (npz.len() as u64).into());
            m.insert("npz_crc32".into(), crc32fast::hash(npz).into());
            json = serde_json::to_vec(&m).expect("a map serialises");
        }
    }
    if let Ok((d, meta)) = mpg_envs::dataset::load_bytes(&json, npz, Path::new("fuzz")) {
        assert_eq!(d.num_episodes(), meta.num_episodes);
        assert_eq!(d.num_steps(), meta.num_steps);
        let mut steps = 0;
        for i in 0..d.num_episodes() {
            let e = d.episode(i);
            assert_eq!(e.observations.len(), e.len() * d.obs_dim);
            assert_eq!(e.actions.len(), e.len() * d.act_dim);
            steps += e.len();
        }
        assert_eq!(steps, d.num_steps());
    }
});
