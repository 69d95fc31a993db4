//! Embeds the commit `mpg` is built from (`MPG_BUILD_COMMIT`), so every run it writes can name
//! the code that made it. Outside a git checkout (a source tarball) the commit is `unknown`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    // No optional locks: `git status` would otherwise refresh the index, and a rewritten
    // index is a rerun trigger below (a fresh clone rebuilt on every build).
    let out = Command::new("git")
        .arg("--no-optional-locks")
        .arg("-C")
        .arg(dir)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    let dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let commit = git(&dir, &["rev-parse", "--short=12", "HEAD"]).filter(|c| !c.is_empty());
    let value = match &commit {
        Some(c) => {
            // Tracked files only: an untracked scratch file does not make a build dirty.
            let dirty = git(&dir, &["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{c}-dirty")
            } else {
                c.clone()
            }
        }
        None => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=MPG_BUILD_COMMIT={value}");
    // Rebuild when HEAD moves, the branch it names moves, or the index changes (staged or
    // committed edits); `--git-path` resolves these in worktrees too.
    for p in ["HEAD", "index", "packed-refs"] {
        if let Some(f) = git(&dir, &["rev-parse", "--git-path", p]) {
            println!("cargo:rerun-if-changed={}", abs(&dir, &f).display());
        }
    }
    if let Some(r) = git(&dir, &["symbolic-ref", "-q", "HEAD"])
        && let Some(f) = git(&dir, &["rev-parse", "--git-path", &r])
    {
        println!("cargo:rerun-if-changed={}", abs(&dir, &f).display());
    }
}

fn abs(dir: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        dir.join(p)
    }
}
