//! The Open Inference Protocol request decoder (JSON, and the binary tensor data extension's
//! framing) on arbitrary bodies: never a panic, and an accepted batch within the row limit.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, body)) = data.split_first() else {
        return;
    };
    // The low bits pick the framing: none, or a JSON header of `k` bytes.
    let header = (mode & 1 == 1).then(|| (usize::from(mode >> 1) * body.len() / 127).to_string());
    if let Ok(rows) = mpg_server::decode_infer_request(header.as_deref(), body, 3, 1) {
        assert!(rows <= mpg_server::MAX_BATCH);
    }
});
