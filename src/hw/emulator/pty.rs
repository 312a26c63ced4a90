//! A pseudo-terminal pair: the emulator keeps the master (its end of the "cable") and the slave,
//! whose path a client opens as if it were a USB-serial port.
//!
//! The emulator holds its own slave descriptor for the pair's lifetime: without it, reading the
//! master fails with EIO whenever no client has the slave open (before the first open, and after
//! every close), and the emulator would have to reopen the pair and change its path.

use std::ffi::CStr;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;
use std::time::Duration;

/// One pseudo-terminal, master side non-blocking.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    /// Held open so the master never sees a hang-up; never read or written here.
    _slave: OwnedFd,
    path: PathBuf,
}

fn check(ret: libc::c_int) -> io::Result<libc::c_int> {
    if ret < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(ret)
    }
}

impl Pty {
    /// Opens a new pair, sets the slave to raw mode (no echo, no line editing, no CR/LF
    /// translation: 8-bit bytes pass unchanged) and the master to non-blocking.
    pub fn open() -> io::Result<Self> {
        // SAFETY: plain libc calls on descriptors this function owns; every result is checked.
        unsafe {
            let fd = check(libc::posix_openpt(
                libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
            ))?;
            let master = OwnedFd::from_raw_fd(fd);
            check(libc::grantpt(fd))?;
            check(libc::unlockpt(fd))?;
            let mut name = [0 as libc::c_char; 128];
            let err = libc::ptsname_r(fd, name.as_mut_ptr(), name.len());
            if err != 0 {
                return Err(io::Error::from_raw_os_error(err));
            }
            let path = PathBuf::from(CStr::from_ptr(name.as_ptr()).to_string_lossy().as_ref());
            let path_c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
                .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
            let sfd = check(libc::open(
                path_c.as_ptr(),
                libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC,
            ))?;
            let slave = OwnedFd::from_raw_fd(sfd);
            let mut tio: libc::termios = std::mem::zeroed();
            check(libc::tcgetattr(sfd, &mut tio))?;
            libc::cfmakeraw(&mut tio);
            check(libc::tcsetattr(sfd, libc::TCSANOW, &tio))?;
            let flags = check(libc::fcntl(fd, libc::F_GETFL))?;
            check(libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK))?;
            Ok(Self {
                master,
                _slave: slave,
                path,
            })
        }
    }

    /// The slave's path (`/dev/pts/N`), for the client.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    /// Waits up to `timeout` for bytes from the client and returns them (empty on timeout).
    pub fn read_timeout(&self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let mut pfd = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
        // SAFETY: one valid pollfd.
        let ready = unsafe { libc::poll(&mut pfd, 1, ms) };
        if ready < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(0)
            } else {
                Err(e)
            };
        }
        if ready == 0 {
            return Ok(0);
        }
        // SAFETY: buf is valid for buf.len() bytes.
        let n = unsafe { libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(0),
                _ => Err(e),
            };
        }
        Ok(n as usize)
    }

    /// Writes what the pty takes without blocking and returns how many bytes it took. When no
    /// client reads, the slave's input queue fills (4 KiB on Linux) and the rest is dropped, as
    /// bytes on a cable nobody listens to.
    pub fn write_nonblocking(&self, bytes: &[u8]) -> io::Result<usize> {
        let mut done = 0;
        while done < bytes.len() {
            let rest = &bytes[done..];
            // SAFETY: rest is valid for rest.len() bytes.
            let n =
                unsafe { libc::write(self.master.as_raw_fd(), rest.as_ptr().cast(), rest.len()) };
            if n < 0 {
                let e = io::Error::last_os_error();
                return match e.kind() {
                    io::ErrorKind::Interrupted => continue,
                    io::ErrorKind::WouldBlock => Ok(done),
                    _ => Err(e),
                };
            }
            done += n as usize;
        }
        Ok(done)
    }
}
