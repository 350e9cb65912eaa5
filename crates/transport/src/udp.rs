//! The UDP endpoint: one nonblocking socket, bound to a listen address, sending to an
//! optional destination.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::sync::{Arc, Mutex, OnceLock};
use std::task::{Context, Poll, ready};
use std::time::{Duration, Instant};

use socket2::{Domain, Protocol, Socket, Type};
use tokio::io::Interest;
use tokio::io::unix::AsyncFd;

use crate::{Peer, Transport};

/// Socket options of a [`UdpEndpoint`]; the defaults are the services'.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdpOptions {
    /// SO_RCVBUF, bytes (the kernel may clamp it to `net.core.rmem_max`): room for a burst
    /// while the service is busy. Default 1 MiB.
    pub recv_buffer_bytes: usize,
    /// SO_REUSEADDR, so that a restarted service binds its port again at once. Default true.
    pub reuse_address: bool,
}

impl Default for UdpOptions {
    fn default() -> Self {
        UdpOptions {
            recv_buffer_bytes: 1 << 20,
            reuse_address: true,
        }
    }
}

/// A UDP endpoint: a socket bound to a listen address (port 0 picks a free one, see
/// [`UdpEndpoint::local_addr`]) that sends to a destination address, if it has one (a pure
/// receiver has none).
///
/// The socket is a std socket in nonblocking mode, so the endpoint works from synchronous
/// code with no runtime ([`Transport::try_recv`], [`Transport::recv_timeout`]). For
/// [`Transport::poll_readable`] it registers the same socket with the tokio runtime of the
/// thread that first polls it (lazily, once, through `tokio::io::unix::AsyncFd`); that
/// runtime must have IO enabled (`enable_io`/`enable_all`; tokio panics otherwise), and the
/// endpoint stays registered with it, so poll it from one runtime. Outside any runtime
/// `poll_readable` returns an error saying so.
///
/// A send the kernel refuses with ECONNREFUSED/ECONNRESET (an ICMP port unreachable from an
/// earlier send: the destination is not up yet, or restarting) is not an error: a sender that
/// goes on publishing treats it as a lost datagram, so [`Transport::send`] returns `Ok`.
/// Receiving skips those errors too (they report earlier sends, not a received datagram).
#[derive(Debug)]
pub struct UdpEndpoint {
    socket: Arc<UdpSocket>,
    local: SocketAddr,
    dest: Option<SocketAddr>,
    /// The socket registered with a tokio runtime, made by the first `poll_readable`.
    async_fd: OnceLock<AsyncFd<Arc<UdpSocket>>>,
    /// Serialises the registration (a second registration of the fd would fail).
    registering: Mutex<()>,
}

impl UdpEndpoint {
    /// Bind `listen` with the default [`UdpOptions`]; `dest` is where [`Transport::send`]
    /// sends (`None` for a receive-only endpoint).
    pub fn bind(listen: SocketAddr, dest: Option<SocketAddr>) -> io::Result<Self> {
        Self::bind_with(listen, dest, &UdpOptions::default())
    }

    /// Bind `listen` with `options`. Errors name the address and the option that failed.
    pub fn bind_with(
        listen: SocketAddr,
        dest: Option<SocketAddr>,
        options: &UdpOptions,
    ) -> io::Result<Self> {
        let ctx = |what: &str, e: io::Error| {
            io::Error::new(e.kind(), format!("UDP endpoint {listen}: {what}: {e}"))
        };
        let s = Socket::new(
            Domain::for_address(listen),
            Type::DGRAM,
            Some(Protocol::UDP),
        )
        .map_err(|e| ctx("creating the socket", e))?;
        s.set_reuse_address(options.reuse_address)
            .map_err(|e| ctx("SO_REUSEADDR", e))?;
        s.set_recv_buffer_size(options.recv_buffer_bytes)
            .map_err(|e| ctx("SO_RCVBUF (recv_buffer_bytes)", e))?;
        s.set_nonblocking(true).map_err(|e| ctx("O_NONBLOCK", e))?;
        s.bind(&listen.into()).map_err(|e| ctx("binding", e))?;
        let socket: UdpSocket = s.into();
        let local = socket
            .local_addr()
            .map_err(|e| ctx("reading the bound address", e))?;
        Ok(UdpEndpoint {
            socket: Arc::new(socket),
            local,
            dest,
            async_fd: OnceLock::new(),
            registering: Mutex::new(()),
        })
    }

    /// An endpoint of a socket the caller bound and set up itself (options this type does
    /// not set, such as IP_TOS); it is made nonblocking.
    pub fn from_std(socket: UdpSocket, dest: Option<SocketAddr>) -> io::Result<Self> {
        socket.set_nonblocking(true)?;
        let local = socket.local_addr()?;
        Ok(UdpEndpoint {
            socket: Arc::new(socket),
            local,
            dest,
            async_fd: OnceLock::new(),
            registering: Mutex::new(()),
        })
    }

    /// The address the socket is bound to (the port chosen when `listen` had port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Where [`Transport::send`] sends, if anywhere.
    pub fn destination(&self) -> Option<SocketAddr> {
        self.dest
    }

    /// The std socket, for options this type does not set (IP_TOS, ...). Keep it nonblocking.
    pub fn socket(&self) -> &UdpSocket {
        &self.socket
    }

    fn send_to(&self, datagram: &[u8], to: SocketAddr) -> io::Result<()> {
        match self.socket.send_to(datagram, to) {
            Ok(_) => Ok(()),
            Err(e) if is_icmp_report(&e) => Ok(()),
            Err(e) => Err(io::Error::new(
                e.kind(),
                format!("UDP endpoint {}: sending to {to}: {e}", self.local),
            )),
        }
    }

    /// The runtime registration, made on first use.
    fn async_fd(&self) -> io::Result<&AsyncFd<Arc<UdpSocket>>> {
        if let Some(fd) = self.async_fd.get() {
            return Ok(fd);
        }
        let _g = self.registering.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(fd) = self.async_fd.get() {
            return Ok(fd);
        }
        if tokio::runtime::Handle::try_current().is_err() {
            return Err(io::Error::other(format!(
                "UDP endpoint {}: poll_readable needs a tokio runtime (with IO enabled) on \
                 this thread; use try_recv/recv_timeout without one",
                self.local
            )));
        }
        // SAFETY: the AsyncFd owns a clone of the Arc, so the socket (and its descriptor) stays
        // open and the same until the AsyncFd is dropped; nothing replaces it (no get_mut).
        let registered =
            unsafe { AsyncFd::register_with_interest(self.socket.clone(), Interest::READABLE) };
        let fd = registered.map_err(|e| {
            let e: io::Error = e.into();
            io::Error::new(
                e.kind(),
                format!(
                    "UDP endpoint {}: registering with the tokio runtime: {e}",
                    self.local
                ),
            )
        })?;
        Ok(self.async_fd.get_or_init(|| fd))
    }

    /// Wait until the socket is readable or `timeout` passed; true when readable.
    fn wait_readable(&self, timeout: Duration) -> io::Result<bool> {
        let mut pfd = libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        #[cfg(any(target_os = "linux", target_os = "android"))]
        let n = {
            let ts = libc::timespec {
                tv_sec: timeout.as_secs().min(libc::time_t::MAX as u64) as libc::time_t,
                tv_nsec: timeout.subsec_nanos() as _,
            };
            // SAFETY: one valid pollfd, a valid timespec, no signal mask.
            unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) }
        };
        #[cfg(not(any(target_os = "linux", target_os = "android")))]
        let n = {
            // poll(2) counts milliseconds: round up so that the wait is never shorter.
            let ms = timeout.as_nanos().div_ceil(1_000_000).min(i32::MAX as u128) as i32;
            // SAFETY: one valid pollfd.
            unsafe { libc::poll(&mut pfd, 1, ms) }
        };
        if n < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(io::Error::new(
                e.kind(),
                format!("UDP endpoint {}: waiting to receive: {e}", self.local),
            ));
        }
        Ok(n > 0)
    }
}

/// ECONNREFUSED/ECONNRESET: an ICMP error that an earlier send caused, reported by a later
/// call; EINTR: a signal. None of them is the socket's end.
fn is_icmp_report(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionReset
            | io::ErrorKind::Interrupted
    )
}

impl Transport for UdpEndpoint {
    fn send(&self, datagram: &[u8]) -> io::Result<()> {
        match self.dest {
            Some(to) => self.send_to(datagram, to),
            None => Err(io::Error::new(
                io::ErrorKind::NotConnected,
                format!(
                    "UDP endpoint {} has no destination address (a receive-only endpoint): \
                     nothing to send to",
                    self.local
                ),
            )),
        }
    }

    fn reply(&self, to: &Peer, datagram: &[u8]) -> io::Result<()> {
        match to {
            Peer::Udp(addr) => self.send_to(datagram, *addr),
            other => Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "UDP endpoint {} cannot reply to {other}: not a UDP address",
                    self.local
                ),
            )),
        }
    }

    fn try_recv(&self, buf: &mut [u8]) -> io::Result<Option<(usize, Peer)>> {
        loop {
            match self.socket.recv_from(buf) {
                Ok((n, from)) => return Ok(Some((n, Peer::Udp(from)))),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) if is_icmp_report(&e) => continue,
                Err(e) => {
                    return Err(io::Error::new(
                        e.kind(),
                        format!("UDP endpoint {}: receiving: {e}", self.local),
                    ));
                }
            }
        }
    }

    fn recv_timeout(&self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<(usize, Peer)>> {
        let deadline = Instant::now().checked_add(timeout);
        loop {
            if let Some(got) = self.try_recv(buf)? {
                return Ok(Some(got));
            }
            let left = match deadline {
                Some(d) => d.saturating_duration_since(Instant::now()),
                None => timeout,
            };
            if left.is_zero() {
                return Ok(None);
            }
            // Readable or not, try again: a wake-up may be a consumed ICMP report or a signal.
            self.wait_readable(left)?;
        }
    }

    fn poll_readable(&self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let fd = match self.async_fd() {
            Ok(fd) => fd,
            Err(e) => return Poll::Ready(Err(e)),
        };
        loop {
            let mut guard = ready!(fd.poll_read_ready(cx))?;
            // tokio's readiness is edge-triggered and stays set until cleared: peek to learn
            // whether a datagram is really queued; `try_io` clears the readiness on
            // WouldBlock, so that the next poll waits for the next datagram.
            let mut probe = [0u8; 1];
            match guard.try_io(|s| s.get_ref().peek_from(&mut probe)) {
                Ok(Ok(_)) => return Poll::Ready(Ok(())),
                // A consumed ICMP report: look again.
                Ok(Err(e)) if is_icmp_report(&e) => continue,
                Ok(Err(e)) => {
                    return Poll::Ready(Err(io::Error::new(
                        e.kind(),
                        format!("UDP endpoint {}: waiting to receive: {e}", self.local),
                    )));
                }
                Err(_would_block) => continue,
            }
        }
    }

    fn dropped(&self) -> u64 {
        0
    }
}
