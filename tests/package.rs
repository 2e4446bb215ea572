//! The Debian package (`cargo deb`, docs/robot.md "On the robot"): what it holds, with modes and
//! owners; lintian's verdict; the systemd unit as systemd reads it; and its maintainer
//! scripts, run by dpkg in a scratch root through install, upgrade over an operator's edited
//! conffile, remove and purge.
//!
//! The package is cargo-deb's, built here from the tests' own binary (the `deb-check`
//! profile names the debug build, which cargo-deb takes by no other name) so the suite
//! compiles nothing twice; `./dev package` builds the release one from the same metadata.
//! Tools: cargo-deb, lintian, dpkg-dev, fakeroot (`scripts/ensure-package-tools`, which
//! `./dev test` runs first). dpkg runs under fakeroot in chrootless mode (`DPKG_ROOT`), so
//! the same scripts a robot runs act on the scratch root only, as root or not.

#[path = "support/bin.rs"]
mod bin;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The repository.
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The target folder the tests' binary was built in.
fn target() -> PathBuf {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_earshot"));
    bin.parent().and_then(Path::parent).unwrap().to_path_buf()
}

fn run(cmd: &mut Command) -> Output {
    let o = cmd.output().unwrap_or_else(|e| {
        panic!("cannot run {cmd:?}: {e} (scripts/ensure-package-tools installs the package tools)")
    });
    o
}

fn ok(cmd: &mut Command) -> String {
    let o = run(cmd);
    assert!(
        o.status.success(),
        "{cmd:?}: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The package, built once per test binary.
fn deb() -> &'static Path {
    static DEB: OnceLock<PathBuf> = OnceLock::new();
    DEB.get_or_init(|| {
        let dir = target().join("deb-check");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(env!("CARGO_BIN_EXE_earshot"), dir.join("earshot")).unwrap();
        let man = dir.join("man");
        let _ = std::fs::remove_dir_all(&man);
        ok(bin::earshot().args(["manpage", "--dir"]).arg(&man));
        let out = dir.join("out");
        let _ = std::fs::remove_dir_all(&out);
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let printed = ok(Command::new(cargo)
            .current_dir(root())
            .args([
                "deb",
                "--no-build",
                "--profile",
                "deb-check",
                "--strip",
                "--fast",
            ])
            .arg("--output")
            .arg(&out));
        let deb = PathBuf::from(printed.trim().lines().last().unwrap_or_default());
        assert!(deb.is_file(), "cargo deb printed {printed:?}");
        deb
    })
}

/// `dpkg-deb -c`: each path (without its leading `.`) with its mode string and owner.
fn contents(deb: &Path) -> BTreeMap<String, (String, String)> {
    ok(Command::new("dpkg-deb").arg("-c").arg(deb))
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let path = f[5].trim_start_matches('.').to_string();
            (path, (f[0].to_string(), f[1].to_string()))
        })
        .collect()
}

#[test]
fn the_package_holds_the_daemon_its_unit_its_conffile_and_its_docs() {
    let deb = deb();
    let c = contents(deb);
    let file = |p: &str, mode: &str| {
        let (m, owner) = c
            .get(p)
            .unwrap_or_else(|| panic!("{p} not in the package: {c:?}"));
        assert_eq!((m.as_str(), owner.as_str()), (mode, "0/0"), "{p}");
    };
    file("/usr/bin/earshot", "-rwxr-xr-x");
    for page in [
        "earshot",
        "earshot-run",
        "earshot-doctor",
        "earshot-calibrate",
        "earshot-probe",
    ] {
        file(&format!("/usr/share/man/man1/{page}.1.gz"), "-rw-r--r--");
    }
    file("/lib/systemd/system/earshot.service", "-rw-r--r--");
    file("/etc/earshot/earshot.toml", "-rw-r--r--");
    for doc in [
        "README.md",
        "docs/robot.md",
        "docs/configuration.md",
        "docs/img/distance-heading.png",
        "ARCHITECTURE.md",
        "changelog.gz",
        "changelog.Debian.gz",
        "copyright",
        "earshot-layout.json",
        "examples/99-earshot-serial.rules",
        "examples/amigobot.toml",
    ] {
        file(&format!("/usr/share/doc/earshot/{doc}"), "-rw-r--r--");
    }
    // Every entry root's, nothing set-id, nothing writable by others; the state folder is
    // the postinst's (its owner does not exist when the package unpacks).
    for (p, (m, owner)) in &c {
        assert_eq!(owner, "0/0", "{p}");
        assert!(!m.contains('s') && m.as_bytes()[8] != b'w', "{p}: {m}");
        assert!(
            !p.starts_with("/var/"),
            "{p}: the state folder is made by postinst"
        );
    }
    // The conffile is the Pioneer config.
    let conffiles = ok(Command::new("dpkg-deb").arg("-I").arg(deb).arg("conffiles"));
    assert_eq!(conffiles.trim(), "/etc/earshot/earshot.toml");
    let control = ok(Command::new("dpkg-deb").arg("-f").arg(deb));
    for want in [
        "Package: earshot",
        "Depends:",
        "libasound2",
        "libc6",
        "passwd",
    ] {
        assert!(control.contains(want), "{want} in {control}");
    }
    // The maintainer scripts are the repository's.
    for s in ["postinst", "prerm", "postrm"] {
        let got = ok(Command::new("dpkg-deb").arg("-I").arg(deb).arg(s));
        let want = std::fs::read_to_string(root().join("packaging/debian").join(s)).unwrap();
        assert_eq!(got, want, "{s}");
    }
}

/// The warning lintian may give, for a reason (docs/robot.md "On the robot"):
/// `initial-upload-closes-no-bugs` (not an upload to Debian's archive, no ITP bug to
/// close).
const ACCEPTED_LINTIAN: [&str; 1] = ["initial-upload-closes-no-bugs"];

#[test]
fn lintian_finds_no_error_and_only_the_accepted_warnings() {
    let o = run(Command::new("lintian")
        .args(["--fail-on", "error", "--no-tag-display-limit"])
        .arg(deb()));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "lintian: {text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let tag = line.split_whitespace().nth(2).unwrap_or_default();
        assert!(
            line.starts_with("W: ") && ACCEPTED_LINTIAN.contains(&tag),
            "lintian: {line}"
        );
    }
}

/// A scratch root: a dpkg database and the few /etc files useradd edits (Debian's
/// base-passwd has the static dialout and audio groups), with systemd's own targets so
/// `systemd-analyze verify` can resolve the unit's dependencies in it.
fn scratch_root(dir: &Path) -> PathBuf {
    let _ = std::fs::remove_dir_all(dir);
    let r = dir.join("root");
    for d in [
        "etc",
        "var/lib/dpkg/info",
        "var/lib/dpkg/updates",
        "var/lib/dpkg/triggers",
        "var/log",
        "lib/systemd/system",
    ] {
        std::fs::create_dir_all(r.join(d)).unwrap();
    }
    let w = |p: &str, s: &str| std::fs::write(r.join(p), s).unwrap();
    w("var/lib/dpkg/status", "");
    w("etc/passwd", "root:x:0:0:root:/root:/bin/sh\n");
    w("etc/shadow", "root:*:19000:0:99999:7:::\n");
    w("etc/group", "root:x:0:\ndialout:x:20:\naudio:x:29:\n");
    w("etc/gshadow", "root:*::\ndialout:*::\naudio:*::\n");
    std::fs::copy("/etc/login.defs", r.join("etc/login.defs")).unwrap();
    for e in std::fs::read_dir("/lib/systemd/system").unwrap().flatten() {
        let name = e.file_name();
        if name.to_string_lossy().ends_with(".target") {
            let _ = std::fs::copy(e.path(), r.join("lib/systemd/system").join(name));
        }
    }
    r
}

/// dpkg on the scratch root, under fakeroot (its state in `dir/fakeroot.state`, so owners
/// set by postinst are read back by [`owner_mode`]).
fn dpkg(dir: &Path, r: &Path, args: &[&str]) -> String {
    let st = dir.join("fakeroot.state");
    if !st.exists() {
        std::fs::write(&st, "").unwrap();
    }
    ok(Command::new("fakeroot")
        .arg("-i")
        .arg(&st)
        .arg("-s")
        .arg(&st)
        .arg("--")
        .arg("dpkg")
        .arg(format!("--root={}", r.display()))
        .arg(format!("--log={}", r.join("var/log/dpkg.log").display()))
        // Chrootless: the scripts act on $DPKG_ROOT; the root holds no other package, so
        // its dependencies (libc6, libasound2, passwd) are not there to satisfy.
        .args([
            "--force-script-chrootless",
            "--force-depends",
            "--force-not-root",
        ])
        .args(args))
}

/// `uid gid octal-mode` of a path as the fakeroot session sees it.
fn owner_mode(dir: &Path, p: &Path) -> String {
    let st = dir.join("fakeroot.state");
    ok(Command::new("fakeroot")
        .arg("-i")
        .arg(&st)
        .args(["--", "stat", "-c", "%u %g %a"])
        .arg(p))
    .trim()
    .to_string()
}

fn status(r: &Path) -> String {
    let text = std::fs::read_to_string(r.join("var/lib/dpkg/status")).unwrap();
    text.split("\n\n")
        .find(|s| s.contains("Package: earshot"))
        .map(|s| {
            s.lines()
                .filter(|l| l.starts_with("Status:") || l.starts_with("Version:"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .unwrap_or_default()
}

#[test]
fn systemd_reads_the_unit_without_a_complaint() {
    let dir = std::env::temp_dir().join(format!("earshot-deb-unit-{}", std::process::id()));
    let r = scratch_root(&dir);
    dpkg(&dir, &r, &["--unpack", deb().to_str().unwrap()]);
    let o = run(Command::new("systemd-analyze")
        .arg("verify")
        .arg(format!("--root={}", r.display()))
        .arg("earshot.service"));
    let err = String::from_utf8_lossy(&o.stderr);
    // An unknown key or a bad value is only a warning to systemd: none may be printed.
    assert!(
        o.status.success() && err.trim().is_empty(),
        "systemd-analyze verify: {err}"
    );
    // And the hardening, as systemd scores it (0 best, 10 worst): printed for the note.
    let o = run(Command::new("systemd-analyze")
        .args(["security", "--offline=true", "--no-pager"])
        .arg(format!("--root={}", r.display()))
        .arg("earshot.service"));
    let text = String::from_utf8_lossy(&o.stdout);
    let level = text
        .lines()
        .find_map(|l| l.split("earshot.service: ").nth(1))
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no exposure level in {text}"));
    eprintln!("systemd-analyze security: exposure {level}");
    assert!(level <= 2.0, "exposure {level}: {text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The package with another version and a changed default config: the next release, as
/// dpkg sees one (unpacked, edited, rebuilt; its md5sums made again).
fn next_release(dir: &Path, deb: &Path) -> PathBuf {
    let tree = dir.join("next");
    ok(Command::new("dpkg-deb").arg("-R").arg(deb).arg(&tree));
    let control = tree.join("DEBIAN/control");
    let text = std::fs::read_to_string(&control).unwrap();
    std::fs::write(
        &control,
        text.replace("Version: 0.1.0-1", "Version: 0.1.1-1"),
    )
    .unwrap();
    let conf = tree.join("etc/earshot/earshot.toml");
    let mut c = std::fs::read_to_string(&conf).unwrap();
    c.push_str("# 0.1.1: a new default\n");
    std::fs::write(&conf, c).unwrap();
    ok(Command::new("sh").current_dir(&tree).arg("-c").arg(
        "find . -path ./DEBIAN -prune -o -type f ! -path './etc/*' -printf '%P\\0' \
         | xargs -0 md5sum > DEBIAN/md5sums",
    ));
    let out = dir.join("earshot_0.1.1-1_amd64.deb");
    ok(Command::new("fakeroot")
        .args(["dpkg-deb", "--build", "-Zgzip", "-z1"])
        .arg(&tree)
        .arg(&out));
    out
}

#[test]
fn install_upgrade_remove_and_purge_do_what_they_say_in_a_scratch_root() {
    let dir = std::env::temp_dir().join(format!("earshot-deb-life-{}", std::process::id()));
    let r = scratch_root(&dir);
    let host_passwd = std::fs::read("/etc/passwd").unwrap();
    let deb = deb();

    // Install: the user, in the serial and sound groups; the state folder, its own.
    dpkg(&dir, &r, &["-i", deb.to_str().unwrap()]);
    assert_eq!(status(&r), "Status: install ok installed Version: 0.1.0-1");
    let passwd = std::fs::read_to_string(r.join("etc/passwd")).unwrap();
    let user = passwd
        .lines()
        .find(|l| l.starts_with("earshot:"))
        .unwrap_or_else(|| panic!("no earshot user: {passwd}"));
    let f: Vec<&str> = user.split(':').collect();
    let (uid, gid) = (f[2], f[3]);
    assert!(uid.parse::<u32>().unwrap() < 1000, "a system user: {user}");
    assert_eq!(
        (f[5], f[6]),
        ("/var/lib/earshot", "/usr/sbin/nologin"),
        "{user}"
    );
    let group = std::fs::read_to_string(r.join("etc/group")).unwrap();
    for g in ["dialout:x:20:earshot", "audio:x:29:earshot"] {
        assert!(group.lines().any(|l| l == g), "{g} in {group}");
    }
    for d in ["", "/library", "/calibration", "/runs"] {
        let p = r.join(format!("var/lib/earshot{d}"));
        assert_eq!(
            owner_mode(&dir, &p),
            format!("{uid} {gid} 750"),
            "{}",
            p.display()
        );
    }
    assert_eq!(owner_mode(&dir, &r.join("usr/bin/earshot")), "0 0 755");
    let shipped = std::fs::read_to_string(root().join("configs/p3dx.toml")).unwrap();
    let conf = r.join("etc/earshot/earshot.toml");
    assert_eq!(std::fs::read_to_string(&conf).unwrap(), shipped);
    // The installed binary is whole (stripped, it still runs).
    let v = ok(Command::new(r.join("usr/bin/earshot")).arg("--version"));
    assert!(v.starts_with("earshot "), "{v}");

    // The operator edits the config; the robot learns a controller.
    let edited = format!("{shipped}# robot 7: port set\n");
    std::fs::write(&conf, &edited).unwrap();
    let learned = r.join("var/lib/earshot/library/p3dx-reactive-1.json");
    std::fs::write(&learned, "{\"learned\": true}\n").unwrap();

    // Upgrade to a release whose default config changed: the operator's edit stays, the
    // new default lands beside it, the library is untouched, the user made once.
    let next = next_release(&dir, deb);
    dpkg(&dir, &r, &["--force-confold", "-i", next.to_str().unwrap()]);
    assert_eq!(status(&r), "Status: install ok installed Version: 0.1.1-1");
    assert_eq!(std::fs::read_to_string(&conf).unwrap(), edited);
    let dist = std::fs::read_to_string(r.join("etc/earshot/earshot.toml.dpkg-dist")).unwrap();
    assert!(dist.ends_with("# 0.1.1: a new default\n"), "{dist}");
    assert_eq!(
        std::fs::read_to_string(&learned).unwrap(),
        "{\"learned\": true}\n"
    );
    let passwd = std::fs::read_to_string(r.join("etc/passwd")).unwrap();
    assert_eq!(passwd.matches("\nearshot:").count(), 1, "{passwd}");

    // Remove: the program and its unit go; the config, the library and the user stay.
    dpkg(&dir, &r, &["-r", "earshot"]);
    assert_eq!(
        status(&r),
        "Status: deinstall ok config-files Version: 0.1.1-1"
    );
    assert!(!r.join("usr/bin/earshot").exists());
    assert!(!r.join("lib/systemd/system/earshot.service").exists());
    assert_eq!(std::fs::read_to_string(&conf).unwrap(), edited);
    assert!(learned.is_file(), "remove keeps the library");

    // Purge: the config and the state folder go too.
    dpkg(&dir, &r, &["-P", "earshot"]);
    assert_eq!(status(&r), "");
    assert!(!conf.exists() && !r.join("etc/earshot").exists());
    assert!(
        !r.join("var/lib/earshot").exists(),
        "purge deletes the library"
    );

    // Nothing of it reached the machine running the test.
    assert_eq!(std::fs::read("/etc/passwd").unwrap(), host_passwd);
    std::fs::remove_dir_all(&dir).unwrap();
}
