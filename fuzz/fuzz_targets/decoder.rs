//! Fuzz target: any byte stream, fed in arbitrary chunks, through the decoder and every
//! packet parser on both sides of the link. The property is "no panic, bounded buffer".
#![no_main]

use earshot_base::codec::{Arg, Decoder};
use earshot_base::command::Command;
use earshot_base::packets::{ConfigPac, Identity, Sip};
use earshot_base::profile;
use earshot_base::state::StateTracker;
use earshot_sim::{Robot, RobotConfig};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&split, rest)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(split % 64) + 1;
    let mut dec = Decoder::new();
    let p3dx = profile::by_key("p3dx").unwrap();
    let mut tracker = StateTracker::new(p3dx.clone());
    let mut robot = Robot::new(RobotConfig::new(p3dx));
    for (i, part) in rest.chunks(chunk).enumerate() {
        dec.push(part);
        if i % 7 == 6 {
            dec.on_idle();
        }
        while let Some(p) = dec.next_packet() {
            let _ = Arg::decode(&p.data);
            let _ = Command::from_packet(&p);
            let _ = Identity::decode(&p.data);
            let _ = ConfigPac::decode(&p);
            if let Ok(sip) = Sip::decode(&p) {
                tracker.on_sip(&sip, i as f64 * 0.1);
            }
            let _ = robot.handle(&p, i as f64 * 0.01);
        }
        // After draining, at most one incomplete frame (header + count + 255) is held.
        assert!(dec.pending() <= 258);
    }
});
