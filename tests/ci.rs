//! `.ci/backports.py`: CI adds bookworm-backports through the machine's own bookworm source
//! (its mirror, components and keyring), in the format that source is written in, and names no
//! host of its own.

use std::path::Path;
use std::process::Command;

fn backports(apt: &Path) -> Option<(bool, String)> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join(".ci/backports.py");
    let out = match Command::new("python3").arg(script).arg(apt).output() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("skipped: python3 cannot run here ({e})");
            return None;
        }
    };
    Some((
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    ))
}

#[test]
fn backports_reuse_the_configured_bookworm_mirror() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("sources.list.d");
    std::fs::create_dir_all(&d).unwrap();
    // deb822, as Debian 12 writes it: comments inside the stanza, two suites, a keyring; a
    // disabled stanza and a security one before it must not be taken
    std::fs::write(
        d.join("debian.sources"),
        "Types: deb\nURIs: http://mirror.example/debian\nSuites: bookworm\nComponents: main\nEnabled: no\n\n\
         Types: deb\nURIs: http://mirror.example/debian-security\nSuites: bookworm-security\nComponents: main\n\n\
         Types: deb\n# a snapshot\nURIs: http://proxy.local:3142/debian\nSuites: bookworm bookworm-updates\n\
         Components: main contrib\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n",
    )
    .unwrap();
    let Some((ok, out)) = backports(dir.path()) else {
        return;
    };
    assert!(ok, "{out}");
    assert_eq!(
        out,
        "cssc-bookworm-backports.sources\nTypes: deb\nURIs: http://proxy.local:3142/debian\n\
         Suites: bookworm-backports\nComponents: main contrib\n\
         Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg\n"
    );
    assert!(!out.contains("deb.debian.org"));
    // one-line sources: a suite that only contains "bookworm" is not it; options are kept;
    // sources.list is read before sources.list.d
    std::fs::write(
        dir.path().join("sources.list"),
        "# deb http://old.example/debian bookworm main\n\
         deb https://packages.example/apt cloud-sdk-bookworm main\n\
         deb [arch=amd64 signed-by=/k.gpg] http://mirror.internal/debian bookworm main non-free\n",
    )
    .unwrap();
    let (ok, out) = backports(dir.path()).unwrap();
    assert!(ok);
    assert_eq!(
        out,
        "cssc-bookworm-backports.list\n\
         deb [arch=amd64 signed-by=/k.gpg] http://mirror.internal/debian bookworm-backports main non-free\n"
    );
    // no bookworm source at all: nothing, and a failure the caller falls back on
    let empty = tempfile::tempdir().unwrap();
    let (ok, out) = backports(empty.path()).unwrap();
    assert!(!ok && out.is_empty(), "{out}");
}
