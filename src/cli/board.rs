//! `probelight board`: what a board file sets up, as a maker checks it before the first sweep.

use super::CliResult;
use probelight::board::devices::Allow;
use probelight::board::Board;
use probelight::hw::{ButtonSpec, IndicatorSpec};
use std::path::Path;

pub fn show(path: &Path) -> CliResult {
    let board = Board::load(path)?;
    println!("{}", board.chosen.clone().unwrap_or_else(|| format!("board {} ({})", board.name, path.display())));
    let c = &board.camera;
    let sensor = board.sensor_profile()?;
    println!(
        "camera    {} at {}x{}, sensor {} ({}-bit {}), exposure {} µs, gain {}",
        c.backend,
        c.width,
        c.height,
        sensor.name,
        sensor.bits,
        format!("{:?}", sensor.cfa).to_uppercase(),
        c.exposure_us,
        c.analogue_gain
    );
    let button = match &board.button {
        ButtonSpec::Sim => "sim (SIGUSR1 short, SIGUSR2 long)".to_owned(),
        ButtonSpec::Gpio { pin, debounce_ms, long_press_ms } => {
            format!("gpio BCM {pin} to ground (debounce {debounce_ms} ms, long press {long_press_ms} ms)")
        }
    };
    println!("button    {button}");
    let light = match &board.indicator {
        IndicatorSpec::Sim => "sim".to_owned(),
        IndicatorSpec::Gpio { pin } => format!("gpio BCM {pin} (an LED to ground)"),
        IndicatorSpec::Serial { device, baud, .. } => format!("serial {} at {baud}", device.display()),
    };
    println!("light     {light}");
    println!("console   {} at {}", board.console.device, board.console.baud);
    let page = if board.web.listen.is_empty() { "none".to_owned() } else { board.web.listen.join(" ") };
    println!("page      {page}");
    println!("sessions  {}", board.storage.sessions.display());
    for n in board.device_nodes() {
        let allow = match n.allow {
            Allow::Class(c) => format!("char-{c}"),
            Allow::Path => n.path.clone(),
        };
        println!("device    {:<18} {:<16} group {:<8} DeviceAllow={allow}", n.path, n.by, n.group);
    }
    Ok(())
}
