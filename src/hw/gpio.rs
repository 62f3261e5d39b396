//! GPIO button and indicator through `rppal` (BCM pin numbers from the board profile).
//!
//! The button is wired to ground with the internal pull-up: pressed reads low. Edges arrive
//! through rppal's asynchronous interrupt with its debounce; a press lasting `long_press` or more
//! is long. The indicator is an LED: steady on while holding still, off to move on, software-PWM
//! blinking for paused (1 Hz), done (0.5 Hz, short flashes), error (4 Hz) and ball not found
//! (1 Hz, mostly on with a short dark gap).

use super::{Button, HwError, Indicator, Press, Signal};
use rppal::gpio::{Gpio, InputPin, OutputPin, Trigger};
use std::sync::mpsc::{self, Receiver};
use std::time::Duration;

fn gpio_err(pin: u8, e: rppal::gpio::Error) -> String {
    match e {
        rppal::gpio::Error::PermissionDenied(p) => {
            format!("pin {pin}: permission denied on {p}; add the service user to the `gpio` group")
        }
        other => format!("pin {pin}: {other}"),
    }
}

pub struct GpioButton {
    _pin: InputPin,
    presses: Receiver<Press>,
}

impl GpioButton {
    pub fn open(pin: u8, debounce: Duration, long_press: Duration) -> Result<Self, HwError> {
        let err = |e| HwError::Button { name: format!("gpio{pin}"), source: gpio_err(pin, e).into() };
        let mut input = Gpio::new().and_then(|g| g.get(pin)).map_err(err)?.into_input_pullup();
        let (tx, rx) = mpsc::channel();
        let mut pressed_at: Option<Duration> = None;
        input
            .set_async_interrupt(Trigger::Both, Some(debounce), move |event| match event.trigger {
                Trigger::FallingEdge => pressed_at = Some(event.timestamp),
                Trigger::RisingEdge => {
                    if let Some(t0) = pressed_at.take() {
                        let held = event.timestamp.saturating_sub(t0);
                        let _ = tx.send(if held >= long_press { Press::Long } else { Press::Short });
                    }
                }
                _ => {}
            })
            .map_err(err)?;
        Ok(GpioButton { _pin: input, presses: rx })
    }
}

impl Button for GpioButton {
    fn poll(&mut self, wait: Duration) -> Result<Option<Press>, HwError> {
        Ok(self.presses.recv_timeout(wait).ok())
    }
}

pub struct GpioIndicator {
    pin: u8,
    led: OutputPin,
}

impl GpioIndicator {
    pub fn open(pin: u8) -> Result<Self, HwError> {
        let led = Gpio::new()
            .and_then(|g| g.get(pin))
            .map_err(|e| HwError::Indicator { name: format!("gpio{pin}"), source: gpio_err(pin, e).into() })?
            .into_output_low();
        Ok(GpioIndicator { pin, led })
    }
}

impl Indicator for GpioIndicator {
    fn signal(&mut self, s: Signal) -> Result<(), HwError> {
        let blink = |led: &mut OutputPin, hz: f64, duty: f64| led.set_pwm_frequency(hz, duty);
        let result = match s {
            Signal::HoldStill => {
                let _ = self.led.clear_pwm();
                self.led.set_high();
                Ok(())
            }
            Signal::MoveOn | Signal::Idle => {
                let _ = self.led.clear_pwm();
                self.led.set_low();
                Ok(())
            }
            Signal::Paused => blink(&mut self.led, 1.0, 0.5),
            Signal::Done => blink(&mut self.led, 0.5, 0.1),
            Signal::Error => blink(&mut self.led, 4.0, 0.5),
            Signal::NoBall => blink(&mut self.led, 1.0, 0.85),
        };
        result
            .map_err(|e| HwError::Indicator { name: format!("gpio{}", self.pin), source: gpio_err(self.pin, e).into() })
    }
}
