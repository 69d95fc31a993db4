//! Fuzz the JSON options and config parsers every front door uses: whatever the text, parsing
//! (and making an env with options that parse) returns a value or an error, never panics;
//! accepted options survive a round trip through their JSON.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mpg_envs::EnvOptions;
use mpg_envs::json::from_object_str;

/// One env per family: options are resolved (and family-checked) when an env is made.
const IDS: [&str; 3] = [
    "MPG-GridCorners-TopLeft-v0",
    "MPG-Maze2D-v0",
    "MPG-DoorLock-v0",
];

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(o) = EnvOptions::from_json(text) {
        for id in IDS {
            if mpg_envs::make(id, &o).is_ok() {
                // Options an env accepted are written and read back as themselves.
                let back = EnvOptions::from_value(o.to_json()).expect("accepted options re-parse");
                assert_eq!(back, o, "options round trip");
            }
        }
    }
    let _ = mpg_reward::RewardConfig::from_json(text);
    let _ = from_object_str::<mpg_envs::VecEnvConfig>(text);
    let _ = from_object_str::<mpg_envs::dataset::GenerateConfig>(text);
});
