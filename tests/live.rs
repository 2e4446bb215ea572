//! `earshot run --live`: a viewer written from the Foxglove WebSocket protocol's description
//! (tests/py/live_client.py, the websockets package) receives every channel at the tick
//! rate, while a second viewer that subscribes and never reads leaves the loop's tick count
//! and jitter where a run without a live view, beside it, has them.

#[path = "support/bin.rs"]
mod bin;

#[path = "support/live_run.rs"]
mod live_run;
mod peers;

use std::path::Path;
use std::time::Duration;

use live_run::{spawn_run, summary, tmp};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

/// Connects with a 4 KiB receive buffer, subscribes to every advertised channel, then never
/// reads until `done`; returns how many messages it got in all.
async fn stalled_viewer(url: String, done: tokio::sync::oneshot::Receiver<()>) -> usize {
    let addr: std::net::SocketAddr = url.trim_start_matches("ws://").parse().unwrap();
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    let stream = sock.connect(addr).await.unwrap();
    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::client_async(req, stream).await.unwrap();
    let mut got = 0;
    loop {
        match ws.next().await {
            Some(Ok(Message::Text(t))) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    let subs: Vec<serde_json::Value> = v["channels"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .enumerate()
                        .map(|(i, c)| serde_json::json!({"id": i + 1, "channelId": c["id"]}))
                        .collect();
                    let m = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                    ws.send(Message::Text(m.to_string().into())).await.unwrap();
                    break;
                }
            }
            Some(Ok(_)) => got += 1,
            other => panic!("the live view closed before advertising: {other:?}"),
        }
    }
    // Stalled: nothing read while the run goes on.
    let _ = done.await;
    while let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(2), ws.next()).await {
        if matches!(m, Message::Binary(_)) {
            got += 1;
        }
    }
    got
}

#[test]
fn the_live_view_serves_every_channel_at_the_tick_rate_and_a_stalled_viewer_costs_the_loop_nothing()
{
    let seconds = 16;
    // The viewer's Python first: on a fresh machine making its environment takes longer
    // than the run, and a viewer started after the daemon ended is refused (issue 29).
    peers::python();
    // Side by side, so both loops run under the same load: one with the live view and its
    // two viewers, one without a live view.
    let sim = Path::new("configs/sim.toml");
    let (plain, plain_err, _) = spawn_run("plain", seconds, false, sim);
    let (live, live_err, url) = spawn_run("live", seconds, true, sim);
    let url = url
        .recv_timeout(Duration::from_secs(30))
        .expect("the live view's address on stderr");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (stop_stalled, done) = tokio::sync::oneshot::channel();
    let stalled = rt.spawn(stalled_viewer(url.clone(), done));
    let report = peers::run_json("live_client.py", &[url.as_str(), "6"]);
    let with_live = summary(live, &live_err);
    let _ = stop_stalled.send(());
    let stalled_got = rt.block_on(stalled).unwrap();
    let without = summary(plain, &plain_err);
    eprintln!("viewer: {report}");
    eprintln!("with the live view: {with_live}");
    eprintln!("without: {without}");
    eprintln!("the stalled viewer got {stalled_got} messages");

    let want = [
        ("/tf", "foxglove.FrameTransforms", "protobuf"),
        ("/earshot/odom", "foxglove.PoseInFrame", "protobuf"),
        ("/earshot/leader", "foxglove.PoseInFrame", "protobuf"),
        ("/earshot/follower", "foxglove.PoseInFrame", "protobuf"),
        ("/earshot/truth", "foxglove.PoseInFrame", "protobuf"),
        ("/earshot/ears", "earshot.Ears", "json"),
        ("/earshot/state", "earshot.State", "json"),
        ("/earshot/events", "foxglove.Log", "protobuf"),
    ];
    for (topic, schema, enc) in want {
        let c = &report["channels"][topic];
        assert_eq!(c["schemaName"], schema, "{topic}: {c}");
        assert_eq!(c["encoding"], enc, "{topic}: {c}");
    }
    // Every per-tick channel at the tick rate (10 Hz), by the stamps and by the clock.
    let stamp_hz = report["state_stamp_rate_hz"].as_f64().unwrap();
    let rx_hz = report["state_rate_hz"].as_f64().unwrap();
    assert!((stamp_hz - 10.0).abs() < 0.3, "{stamp_hz} Hz");
    assert!((rx_hz - 10.0).abs() < 1.5, "{rx_hz} Hz");
    let n = report["counts"]["/earshot/state"].as_u64().unwrap();
    assert!(n >= 55, "{n} state messages in 6 s");
    for (topic, _, _) in &want[..7] {
        let c = report["counts"][topic].as_u64().unwrap_or(0);
        assert!(c.abs_diff(n) <= 1, "{topic}: {c} messages, state {n}");
    }
    assert_eq!(report["last_state"]["phase"], "exploring");
    assert!(report["last_state"]["sips"].as_u64().unwrap() > 0);
    // The loop lost nothing to the viewers.
    let ticks = with_live["ticks"].as_u64().unwrap();
    assert!(ticks >= u64::from(seconds) * 10 - 1, "{ticks} ticks");
    assert_eq!(with_live["live_viewers_max"], 2, "{with_live}");
    assert_eq!(with_live["live"], url.as_str());
    assert!(without["live"].is_null());
    // What the stalled viewer holds came from the buffers, not from the loop's time: on
    // loopback the kernel takes a megabyte or more before the server's backlog (and its
    // drop of the oldest) is reached; either way the send never waits.
    assert!(stalled_got as u64 <= ticks * 8, "{stalled_got} messages");
    let (a, b) = (
        with_live["tick_jitter_p99_ms"].as_f64().unwrap(),
        without["tick_jitter_p99_ms"].as_f64().unwrap(),
    );
    assert!(a < 20.0, "tick jitter p99 {a} ms with the live view");
    assert!(
        a <= b + 5.0,
        "tick jitter p99 {a} ms with the live view, {b} ms without"
    );
}

#[test]
fn a_live_address_in_use_is_a_runtime_failure_and_a_malformed_one_a_usage_error() {
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap().to_string();
    let dir = tmp("busy");
    let o = bin::earshot()
        .args([
            "run",
            "--fast",
            "--blank",
            "--duration",
            "5",
            "--live",
            &addr,
        ])
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--library")
        .arg(dir.join("lib"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cannot serve the live view on {addr}")) && err.contains("--live"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // Checked before the work: no partial run folder is left (issue 23.4).
    assert!(
        !dir.join("run").exists(),
        "a partial run folder was left: {err}"
    );
    let o = bin::earshot()
        .args(["run", "--fast", "--live", "localhost-8765"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--live"));
}
