//! The config keys are defined once (src/config/keys.rs): the file's tables hold exactly
//! those keys, every validator's key is one of them, the kernels' own defaults agree with
//! them, and docs/configuration.md is what they generate (`./dev docs` rewrites it).

use std::collections::BTreeSet;
use std::path::Path;

use earshot::config::keys::{key, reference, Dflt, KEYS};
use earshot::config::RawConfig;

/// The page generated from the keys is the page committed. `EARSHOT_BLESS=1` writes it.
#[test]
fn the_configuration_reference_is_generated_from_the_keys() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let page = root.join("docs/configuration.md");
    let want = reference();
    if std::env::var_os("EARSHOT_BLESS").is_some() {
        std::fs::write(&page, &want).unwrap();
    }
    let have = std::fs::read_to_string(&page).unwrap();
    assert!(
        have == want,
        "docs/configuration.md differs from what src/config/keys.rs generates: run `./dev docs` \
         (first differing line: {:?})",
        have.lines()
            .zip(want.lines())
            .find(|(a, b)| a != b)
            .map(|(a, b)| format!("{a} ≠ {b}"))
    );
}

/// The keys serde's mirror of a table accepts, from its own error for an unknown one.
fn accepted(table: &str) -> BTreeSet<String> {
    let head = match table.strip_suffix("[]") {
        Some(t) => format!("[[{t}]]"),
        None => format!("[{table}]"),
    };
    let text = format!("{head}\nzz_not_a_key = 1\n");
    let err = RawConfig::parse(&text, Path::new("probe.toml"))
        .err()
        .unwrap_or_else(|| panic!("{table}: an unknown key was accepted"))
        .to_string();
    let list = err
        .split_once("expected ")
        .unwrap_or_else(|| panic!("{table}: {err}"))
        .1;
    list.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

#[test]
fn every_table_holds_exactly_the_keys_of_the_key_table() {
    let tables: BTreeSet<&str> = KEYS.iter().map(|k| k.table()).collect();
    for table in tables {
        let defined: BTreeSet<String> = KEYS
            .iter()
            .filter(|k| k.table() == table)
            .map(|k| k.name().to_string())
            .collect();
        // A table's sub-tables are keys of it that the key table lists as tables of their own.
        let nested: BTreeSet<String> = KEYS
            .iter()
            .filter_map(|k| {
                let sub = k.table().strip_prefix(table)?.strip_prefix('.')?;
                Some(sub.trim_end_matches("[]").split('.').next()?.to_string())
            })
            .collect();
        let accepted = accepted(table);
        let listed: BTreeSet<String> = defined.union(&nested).cloned().collect();
        assert_eq!(
            accepted, listed,
            "[{table}]: the file's keys vs the key table's"
        );
    }
}

/// Every key a validator names is in the table (a missing one would panic at run time).
#[test]
fn every_key_a_validator_names_is_defined() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut named = BTreeSet::new();
    for f in ["src/config/sources.rs"] {
        let text = std::fs::read_to_string(root.join(f)).unwrap();
        for call in ["check(path, \"", "or_default(path, \"", "keys::key(\""] {
            for part in text.split(call).skip(1) {
                named.insert(part.split('"').next().unwrap().to_string());
            }
        }
    }
    for dir in ["src/config/validate"] {
        for e in std::fs::read_dir(root.join(dir))
            .into_iter()
            .flatten()
            .flatten()
        {
            let text = std::fs::read_to_string(e.path()).unwrap();
            for call in ["check(path, \"", "or_default(path, \"", "keys::key(\""] {
                for part in text.split(call).skip(1) {
                    named.insert(part.split('"').next().unwrap().to_string());
                }
            }
        }
    }
    assert!(named.len() > 40, "{named:?}");
    for n in &named {
        key(n);
    }
}

/// The kernels keep defaults of their own (their tests build them without a file); they
/// are the table's.
#[test]
fn the_kernels_defaults_are_the_key_tables() {
    let num = |p: &str| key(p).num();
    let l = earshot::core::lifecycle::LearningConfig::blank(
        earshot::core::action::NetKind::Reactive,
        1,
    );
    assert_eq!(l.explore_s, num("learning.explore_s"));
    assert_eq!(l.recent_s, num("learning.recent_s"));
    assert_eq!(l.retrain_explore_s, num("learning.retrain_explore_s"));
    assert_eq!(
        l.train.retrain_min_accuracy_ratio,
        num("learning.retrain_min_accuracy_ratio")
    );
    let c =
        earshot_base::ClientConfig::new(earshot_base::Endpoint::parse("/dev/null", None).unwrap());
    assert_eq!(c.sip_stale.as_millis() as f64, num("base.sip_stale_ms"));
    assert_eq!(
        c.link_timeout.as_millis() as f64,
        num("base.link_timeout_ms")
    );
    assert_eq!(
        c.command_timeout.map_or(0, |d| d.as_millis()) as f64,
        num("base.command_timeout_ms")
    );
    assert_eq!(c.enable_motors, key("base.enable_motors").flag());
    // And a config with nothing in it takes every numeric default from the table.
    let cfg = earshot::config::Config::parse("", Path::new("empty.toml")).unwrap();
    assert_eq!(cfg.run.tick.as_millis() as f64, num("run.tick_ms"));
    assert_eq!(cfg.ears.span_db, num("ears.span_db"));
    assert_eq!(cfg.world.leader_wait_s, num("world.leader_wait_s"));
    assert_eq!(cfg.live.max_viewers as f64, num("live.max_viewers"));
    for k in KEYS {
        if let Some((lo, hi)) = k.range {
            assert!(lo < hi, "{}: {lo}..{hi}", k.path);
            if let Dflt::Num(d) = k.default {
                assert!(
                    (lo..=hi).contains(&d),
                    "{}: default {d} outside {lo}..{hi}",
                    k.path
                );
            }
        }
        assert!(!k.doc.is_empty(), "{} has no doc", k.path);
    }
}

/// The reference names every choice the code accepts, so a profile, signal, cue, preset or
/// material added to the code cannot be missing from the page.
#[test]
fn each_key_names_every_choice_the_code_accepts() {
    let has_all = |path: &str, names: Vec<String>| {
        let doc = key(path).doc;
        let missing: Vec<&String> = names
            .iter()
            .filter(|n| !doc.contains(&format!("`{n}`")))
            .collect();
        assert!(missing.is_empty(), "{path}'s doc lacks {missing:?}");
    };
    let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    has_all(
        "base.profile",
        earshot_base::profile::all()
            .iter()
            .map(|p| p.key.to_string())
            .collect(),
    );
    has_all("leader.signal", own(&earshot_sim::Signal::NAMES));
    has_all(
        "world.sources[].signal",
        own(&earshot_sim::Signal::SOURCE_NAMES[..3]),
    );
    has_all(
        "ears.cues",
        earshot::core::action::Cue::ALL
            .iter()
            .map(|c| c.name().to_string())
            .collect(),
    );
    has_all("world.room.preset", own(&earshot_sim::room::PRESETS));
    has_all(
        "world.room.walls",
        own(&earshot_sim::room::material_names()),
    );
}
