//! A module stuck under a saturating loop: once the loop holds its channel
//! at the opposite limit, "stuck at +c" and "reversed, told -c" put the
//! same heat into the plate, and only the seconds in which the command
//! moved tell them apart. The alarm must not name one of them confidently
//! when the fit cannot tell: it names the other as well.

mod common;

use plate_fdi::AlarmEvent;
use plate_model::FaultKind;
use plate_test_kit::{PI_AT_8K, small_plate_toml};

const N: usize = 16;

fn stuck_run(channel: i32, counts: i32, t_start_s: f64) -> plate_model::Scenario {
    let extra = format!(
        "{PI_AT_8K}[[faults]]\nkind = \"peltier_stuck\"\nchannel = {channel}\nt_start_s = {t_start_s:?}\nmagnitude = {counts}.0\n"
    );
    let text = small_plate_toml("stuck-saturated", N, 900.0, &extra);
    plate_io::load_scenario_text(std::path::Path::new("stuck-saturated.toml"), &text, &[])
        .expect("valid scenario")
}

#[test]
fn a_stuck_module_under_saturation_is_raised_on_its_channel_naming_what_cannot_be_ruled_out() {
    for (channel, counts) in [(5, 4000), (10, -4000)] {
        let sc = stuck_run(channel, counts, 400.0);
        let (alarms, _) = common::watch(&sc, N);
        let lines: Vec<String> = alarms
            .iter()
            .map(|a| format!("{:.1} {:?} {:?} {} {}", a.t, a.event, a.kind, a.channel, a.message))
            .collect();
        eprintln!("{lines:#?}");
        let first =
            alarms.iter().find(|a| a.event == AlarmEvent::Raise).expect("the stuck module is detected");
        assert_eq!(first.channel, channel, "{lines:#?}");
        match first.kind {
            FaultKind::PeltierStuck => {}
            FaultKind::PeltierReversed | FaultKind::PeltierOpen | FaultKind::PeltierDegraded => assert!(
                first.message.contains("or peltier_stuck"),
                "a gain-change kind named without the stuck alternative: {lines:#?}"
            ),
            other => panic!("raised as {other:?}: {lines:#?}"),
        }
    }
}
