//! Give libmpg.so a versioned soname, so a C program linked against ABI major 0 never loads an
//! incompatible major at run time.
//!
//! A program linked with `-Ltarget/release -lmpg` then asks the loader for `libmpg.so.0`,
//! which cargo does not make; the link `libmpg.so.0 -> libmpg.so` beside the library is
//! made here, so the documented `LD_LIBRARY_PATH=target/release ./example` works from a
//! plain `cargo build` (an installed copy gets its links from `scripts/install_c.sh`).

use std::path::Path;

fn main() {
    let major = std::env::var("CARGO_PKG_VERSION_MAJOR").unwrap_or_else(|_| "0".into());
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if os == "linux" {
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libmpg.so.{major}");
        soname_link(&major);
    }
}

/// Link `<profile dir>/libmpg.so.<major>` to `libmpg.so` (a relative link, made once; it
/// dangles until the library is linked). The profile dir is OUT_DIR's third ancestor
/// (`<profile>/build/<pkg>-<hash>/out`). Failing to make it only costs the convenience, so
/// it is a warning, not a build error.
fn soname_link(major: &str) {
    let Ok(out) = std::env::var("OUT_DIR") else {
        return;
    };
    let Some(profile) = Path::new(&out).ancestors().nth(3) else {
        return;
    };
    let link = profile.join(format!("libmpg.so.{major}"));
    if link.symlink_metadata().is_ok() {
        return;
    }
    #[cfg(unix)]
    if let Err(e) = std::os::unix::fs::symlink("libmpg.so", &link) {
        println!("cargo:warning=could not link {}: {e}", link.display());
    }
}
