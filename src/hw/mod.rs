//! Hardware side of the loop: the pure RehaStim 1 wire codec and the elbow sensor's protocol,
//! the serial driver and the sensor's port reader built on them, the rig that puts both behind
//! the session's `Rig` trait, and the process-wide Stop on every way out.
pub mod emulator;
pub mod imu;
pub mod rehastim;
pub mod rig;
pub mod sciencemode;
pub mod sensor_port;
pub mod shutdown;
pub mod watchdog;

#[cfg(test)]
pub(crate) mod pty_device;

/// How long opening a port waits for it to become free.
const PORT_BUSY_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// Opens a serial port, waiting up to [`PORT_BUSY_WAIT`] while it is locked or missing: a port
/// this app has just closed (the connection check before a session) stays locked until its
/// reader thread notices, within one read timeout; a USB adapter may be re-enumerating. A port
/// another program holds still fails, after the wait.
pub(crate) fn open_serial<T>(open: impl Fn() -> serialport::Result<T>) -> serialport::Result<T> {
    let deadline = std::time::Instant::now() + PORT_BUSY_WAIT;
    loop {
        match open() {
            Err(e)
                if e.kind == serialport::ErrorKind::NoDevice
                    && std::time::Instant::now() < deadline =>
            {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            other => return other,
        }
    }
}
