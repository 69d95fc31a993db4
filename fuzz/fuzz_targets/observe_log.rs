//! The observe log's replay on arbitrary bytes: never a panic; whole rows only, each finite
//! with a 0/1 `done`, and the torn tail shorter than a row.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&dims, bytes)) = data.split_first() else {
        return;
    };
    let (od, ad) = (usize::from(dims & 0x0f) + 1, usize::from(dims >> 4) + 1);
    let row = 2 * od + ad + 1;
    if let Ok(r) = mpg_server::observe_log::parse_log(bytes, od, ad) {
        let n = r.done.len();
        assert_eq!(r.obs.len(), n * od);
        assert_eq!(r.act.len(), n * ad);
        assert_eq!(r.next.len(), n * od);
        assert!(r.torn_bytes < 4 * row);
        assert_eq!(n * 4 * row + r.torn_bytes, bytes.len());
        assert!(r.done.iter().all(|&d| d == 0.0 || d == 1.0));
        assert!(r.obs.iter().chain(&r.act).chain(&r.next).all(|v| v.is_finite()));
    }
});
