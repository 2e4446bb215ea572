//! Issue 26.1: `earshot course --convoy N`, a chain by ear in one simulated world — each
//! follower listens for the code of the robot ahead while its own speaker plays its own,
//! every robot heard by every other through the room, each on its own emulated base.

#[path = "support/bin.rs"]
mod bin;

use foxglove::messages::PoseInFrame;
use prost::Message as _;
use serde_json::Value;

fn convoy(args: &[&str]) -> Vec<Value> {
    let o = bin::earshot()
        .args(["course", "--json"])
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| {
            let mut v: Value = serde_json::from_str(l).unwrap();
            v.as_object_mut().unwrap().remove("wall_s");
            v
        })
        .collect()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// Every link of a chain of three classic followers in the hall keeps the robot ahead of
/// it, hearing that robot's code among the leader's and the other followers' (each link
/// is only as good as what it hears: the oracle's figures beside it bound the method).
/// The line holds its spacing: the chain is three links long, each within the formation's
/// band, and a seed repeats exactly. `--plot` draws the convoy and logs each robot's run
/// under its own namespace, so that the three files open together in Foxglove.
#[test]
fn a_classic_convoy_of_three_keeps_every_link_in_the_hall() {
    let dir = bin::tmp("convoy", "plot");
    let plot = dir.to_str().unwrap();
    let args = [
        "--convoy",
        "3",
        "--controller",
        "classic",
        "--room",
        "hall",
        "--laps",
        "1",
        "--seed",
        "2",
        "--plot",
        plot,
    ];
    let rows = convoy(&args);
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    eprintln!("{r}");
    assert_eq!(r["followers"], 3);
    assert_eq!(r["laps_completed"], 1);
    let links = r["links"].as_array().unwrap();
    assert_eq!(links.len(), 3);
    let lead = r["leader_code"].as_u64().unwrap();
    for (k, l) in links.iter().enumerate() {
        let k = k as u64;
        assert_eq!(l["follower"], k + 1);
        assert_eq!(l["listens_for"], lead + k, "{l}");
        assert_eq!(l["plays"], lead + k + 1, "{l}");
        assert_eq!(l["lost"], false, "{l}");
        assert!(f(l, "formation_fraction") >= 0.9, "{l}");
        // The formation band is 1–3 m: a link that closed onto the robot ahead or fell
        // behind would show here, and in its bumps.
        let mean = f(l, "mean_distance_m");
        assert!((1.5..=3.0).contains(&mean), "{l}");
        assert_eq!(l["bump_ticks"], 0, "{l}");
    }
    // The chain is its links, each mean over its own ticks (the chain's over the ticks all
    // share): within a centimetre.
    let chain = f(r, "chain_mean_m");
    let sum: f64 = links.iter().map(|l| f(l, "mean_distance_m")).sum();
    assert!(
        (chain - sum).abs() < 0.01,
        "the chain is its links: {chain} vs {sum}"
    );
    assert!(f(r, "last_to_leader_mean_m") <= chain + 1e-9);
    assert!(f(r, "all_in_formation") >= 0.8, "{r}");
    for png in ["trajectories", "links"] {
        let p = dir.join(format!("classic-convoy-{png}.png"));
        assert!(
            std::fs::metadata(&p).unwrap().len() > 1000,
            "{}",
            p.display()
        );
    }
    let ticks = f(r, "sim_s") * 10.0;
    for k in 1..=3 {
        let bytes = std::fs::read(dir.join(format!("classic-convoy-robot{k}.mcap"))).unwrap();
        let mut odom = Vec::new();
        let mut topics = std::collections::BTreeSet::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            topics.insert(m.channel.topic.clone());
            if m.channel.topic == format!("/robot{k}/earshot/odom") {
                odom.push(PoseInFrame::decode(&m.data[..]).unwrap());
            }
        }
        for t in ["/tf", "/earshot/odom", "/earshot/truth", "/earshot/ears"] {
            let want = if t == "/tf" {
                t.to_string()
            } else {
                format!("/robot{k}{t}")
            };
            assert!(topics.contains(&want), "robot{k}: {want} not in {topics:?}");
        }
        assert!(topics
            .iter()
            .all(|t| t == "/tf" || t.starts_with(&format!("/robot{k}/"))));
        assert!(
            (odom.len() as f64 - ticks).abs() < 3.0,
            "{} odom for {ticks}",
            odom.len()
        );
        assert!(odom.iter().all(|p| p.frame_id == format!("robot{k}/odom")));
    }
    assert_eq!(convoy(&args), rows, "a seed repeats");
}

/// Three learners, one after another, each exploring around the robot ahead of it while
/// that one stands in formation, training on its own memory and following by its own
/// network: the leader leaves when the last of them has its first controller, and every
/// link keeps its predecessor without a bump. Memory-based, seed 5 (issue 26): with the
/// observer's balance tolerance at 0.04 the third follower, riding behind a robot that
/// weaves with it 10–20° off its nose, was fired on while in formation, retrained on its
/// following and was lost (0.741); and before a retrain's window reached back past
/// standing, the second retrained on its wait at the chain's start (training accuracy
/// 0.17).
#[test]
fn a_convoy_of_learners_each_learns_and_keeps_the_robot_ahead() {
    let rows = convoy(&[
        "--convoy",
        "3",
        "--controller",
        "memory",
        "--room",
        "hall",
        "--seed",
        "5",
    ]);
    let r = &rows[0];
    eprintln!("{r}");
    // One after another: each learned after the one ahead of it had, and the leader left
    // after the last.
    let learned: Vec<f64> = r["links"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| f(l, "learned_at_s"))
        .collect();
    assert!(learned.windows(2).all(|w| w[0] < w[1]), "{learned:?}");
    assert!(f(r, "leader_left_s") > learned[2], "{r}");
    for l in r["links"].as_array().unwrap() {
        assert!(l["retrains"].as_u64().unwrap() >= 1, "{l}");
        // Every controller after the first was asked for by an alarm.
        assert!(
            l["alarms"].as_u64().unwrap() + 1 >= l["retrains"].as_u64().unwrap(),
            "{l}"
        );
        assert!(l["explore_ticks"].as_u64().unwrap() > 1000, "{l}");
        assert_eq!(l["lost"], false, "{l}");
        assert!(f(l, "formation_fraction") >= 0.9, "{l}");
        assert_eq!(l["bump_ticks"], 0, "{l}");
        // No ear is faulty here: a correction would be a false one.
        assert_eq!(l["ear_faults"], 0, "{l}");
    }
}

/// The second follower's link in the hall's convoy of two memory-based learners, seed 3,
/// with `[learning] retrain_min_accuracy_ratio` at `ratio`.
fn second_learner(ratio: &str) -> Value {
    let dir = bin::tmp("convoy", &format!("inconsistent-{ratio}"));
    let cfg = dir.join("sim.toml");
    let sim =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/sim.toml")).unwrap();
    let line = sim
        .lines()
        .find(|l| l.starts_with("retrain_min_accuracy_ratio"))
        .expect("configs/sim.toml names the ratio");
    std::fs::write(
        &cfg,
        sim.replace(line, &format!("retrain_min_accuracy_ratio = {ratio}")),
    )
    .unwrap();
    let args = [
        "--convoy",
        "2",
        "--controller",
        "memory",
        "--room",
        "hall",
        "--seed",
        "3",
        "--config",
        cfg.to_str().unwrap(),
    ];
    let rows = convoy(&args);
    rows[0]["links"][1].clone()
}

/// Issue 26: in the hall's convoy of two memory-based learners, seed 3, the second
/// follower's observer fires at 507.8 s, and the retrain's network reproduces its memory at
/// 0.59 where the driving one had reproduced its own at 0.86. It beats the driving network
/// on the held-out memory, so it used to be swapped in; it turned the wrong way at the next
/// corner and drove into a wall with the robot ahead behind it (the link lost, formation
/// 0.587). Refused as inconsistent, the driving network drives on and keeps the robot
/// ahead.
#[test]
fn a_retrain_far_less_consistent_than_the_driving_network_is_refused_and_the_link_holds() {
    let l = second_learner("0.8");
    eprintln!("{l}");
    assert_eq!(l["inconsistent_retrains"], 1, "{l}");
    // Only the first training drove.
    assert_eq!(l["retrains"], 1, "{l}");
    assert_eq!(l["lost"], false, "{l}");
    assert!(f(&l, "formation_fraction") >= 0.85, "{l}");
    assert_eq!(l["wall_ticks"], 0, "{l}");
}

/// The same run with the refusal off (`retrain_min_accuracy_ratio = 0`): the retrain
/// drives, and the link is lost.
#[test]
fn without_the_refusal_the_inconsistent_retrain_drives_and_the_link_is_lost() {
    let l = second_learner("0");
    eprintln!("{l}");
    assert_eq!(l["inconsistent_retrains"], 0, "{l}");
    assert!(l["retrains"].as_u64().unwrap() >= 2, "{l}");
    assert_eq!(l["lost"], true, "{l}");
    assert!(f(&l, "formation_fraction") < 0.7, "{l}");
}

/// Speakers 10 dB quieter than the leader: each follower behind the first sets its ears'
/// scale and its governor from the level the robot ahead plays, and keeps its distance.
#[test]
fn a_quieter_speaker_is_followed_at_the_same_distance() {
    let rows = convoy(&[
        "--convoy",
        "2",
        "--controller",
        "classic",
        "--room",
        "hall",
        "--laps",
        "1",
        "--speaker-db",
        "-30",
    ]);
    let r = &rows[0];
    assert_eq!(f(r, "speaker_level_db"), -30.0);
    for l in r["links"].as_array().unwrap() {
        assert_eq!(l["lost"], false, "{l}");
        assert!(f(l, "formation_fraction") >= 0.9, "{l}");
        assert!((1.5..=3.0).contains(&f(l, "mean_distance_m")), "{l}");
    }
}

/// A convoy's mistakes exit 2 naming the flag or key and the value, before anything opens.
#[test]
fn convoy_mistakes_exit_2_naming_the_flag_and_the_value() {
    let dir = bin::tmp("convoy", "usage");
    let high = dir.join("high.toml");
    std::fs::write(
        &high,
        "[ears]\nsource = \"sim\"\n\n[leader]\nsignal = \"code\"\ncode = 998\n",
    )
    .unwrap();
    let other = dir.join("other.toml");
    std::fs::write(
        &other,
        "[ears]\nsource = \"sim\"\nlisten_for = 4\n\n[leader]\nsignal = \"code\"\ncode = 3\n",
    )
    .unwrap();
    let (high, other) = (high.to_str().unwrap(), other.to_str().unwrap());
    for (args, says) in [
        (
            vec!["--convoy", "6"],
            "--convoy 6: a convoy has 1 to 5 followers",
        ),
        (vec!["--convoy", "0"], "--convoy 0"),
        (
            vec!["--convoy", "2", "--signal", "wide-noise"],
            "every robot of a convoy plays a code",
        ),
        (
            vec!["--convoy", "3", "--config", high],
            "the last follower would play code 1001",
        ),
        (
            vec!["--convoy", "2", "--config", other],
            "ears.listen_for = 4",
        ),
        (
            vec!["--convoy", "2", "--scenario", "ear-fault"],
            "--scenario",
        ),
        (vec!["--speaker-db", "-20"], "give --convoy N"),
        (vec!["--convoy", "2", "--speaker-db", "6"], "--speaker-db 6"),
    ] {
        let o = bin::earshot().arg("course").args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?} should say {says:?}: {err}");
    }
}
