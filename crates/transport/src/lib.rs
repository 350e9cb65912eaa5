//! The services' datagram transport behind one trait, [`Transport`]: UDP ([`UdpEndpoint`],
//! always built) and Zenoh (`ZenohEndpoint`, with the cargo feature `zenoh`).
//!
//! # The contract
//!
//! - A datagram is an opaque byte slice. The transport never looks inside: the protocol crate
//!   authenticates and validates every datagram, whatever carried it, so that stays one code
//!   path. A Zenoh put carries exactly the bytes a UDP datagram would.
//! - Delivery is a datagram's: a datagram arrives whole or not at all, may be lost, and is
//!   never split or merged with another. A datagram longer than the receive buffer is
//!   truncated to it (as `recv_from` does); the protocol then refuses it.
//! - Every received datagram names its [`Peer`], to which [`Transport::reply`] sends an answer
//!   (the protocol's session challenges go back to the source of the refused datagram).
//! - Receiving never blocks unless asked to: [`Transport::try_recv`] returns `Ok(None)` at
//!   once when nothing is queued, [`Transport::recv_timeout`] waits at most its timeout, and
//!   [`Transport::poll_readable`] (or the [`readable`] future) lets a tokio task wait in a
//!   `tokio::select!`.
//! - What the transport itself discarded (a full queue) is counted by [`Transport::dropped`];
//!   what a service accepted from the transport is never taken back.
//!
//! [`Endpoint`] is either kind behind one type, so that a service holds one field whatever
//! its configuration says.
//!
//! The crate is for Unix (Linux first): the UDP endpoint waits with `ppoll(2)`/`poll(2)` and
//! registers its socket's file descriptor with tokio.
#![warn(missing_docs)]

use std::fmt;
use std::future::poll_fn;
use std::io;
use std::net::SocketAddr;
use std::task::{Context, Poll};
use std::time::Duration;

pub mod cli;
pub mod config;
pub mod keys;
pub mod priority;
mod udp;
#[cfg(feature = "zenoh")]
mod zenoh_transport;

pub use cli::{TransportArgs, TransportKind, Wire};
pub use config::{Mode, ZenohConfig};
pub use keys::{KeyError, Keys};
pub use udp::{UdpEndpoint, UdpOptions};
#[cfg(feature = "zenoh")]
pub use zenoh_transport::{ZenohEndpoint, ZenohSession};

/// The id of a Zenoh endpoint, which names the endpoint's reply key
/// (`<prefix>/<track>/reply/<16 hex digits>`, see [`Keys::reply`]). Every put an endpoint
/// makes carries its id in the attachment, so that the receiver can answer it.
///
/// It is a plain number, present whether or not the `zenoh` feature is built, so that code
/// matching on [`Peer`] needs no `cfg`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ReplyTo(pub u64);

impl fmt::Display for ReplyTo {
    /// The 16 lower-case hex digits of the reply key.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

/// Where a received datagram came from, to answer it with [`Transport::reply`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Peer {
    /// A UDP datagram's source address.
    Udp(SocketAddr),
    /// A Zenoh put's sender, by the endpoint id its attachment named.
    Zenoh(ReplyTo),
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Peer::Udp(a) => write!(f, "udp {a}"),
            Peer::Zenoh(r) => write!(f, "zenoh endpoint {r}"),
        }
    }
}

/// One endpoint of a datagram transport: sends to its configured destination, receives what
/// is sent to it, and answers a received datagram's sender.
///
/// All methods take `&self`: an endpoint can be shared (an `Arc`) between a receiving task and
/// a sending one. The trait is object-safe.
pub trait Transport {
    /// Send one datagram to this endpoint's destination (UDP: the configured address; Zenoh:
    /// a put on the configured key expression). `Ok` means handed to the network, not
    /// delivered: like any datagram it may be lost (UDP: a destination not up yet; Zenoh: no
    /// subscriber yet, or a congested link). An endpoint without a destination refuses with
    /// [`io::ErrorKind::NotConnected`], naming what it lacks.
    fn send(&self, datagram: &[u8]) -> io::Result<()>;

    /// Send a datagram back to the sender of a received one (`to` is what
    /// [`Transport::try_recv`] returned). A `Peer` of the other transport's kind is refused
    /// with [`io::ErrorKind::InvalidInput`].
    fn reply(&self, to: &Peer, datagram: &[u8]) -> io::Result<()>;

    /// The next received datagram, copied into `buf`, without waiting: `Ok(Some((len, from)))`,
    /// or `Ok(None)` when none is queued.
    fn try_recv(&self, buf: &mut [u8]) -> io::Result<Option<(usize, Peer)>>;

    /// Like [`Transport::try_recv`] but waits up to `timeout` for a datagram; `Ok(None)` when
    /// none came in that time. A zero timeout is a `try_recv`.
    fn recv_timeout(&self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<(usize, Peer)>>;

    /// Readiness for an async caller: `Ready(Ok(()))` when a datagram is queued (the next
    /// `try_recv` returns it, unless another caller took it first), otherwise `Pending`, and
    /// the context's waker is woken when one arrives. As with tokio's `poll_recv_ready`, only
    /// the waker of the most recent call is woken: one task waits on an endpoint at a time.
    ///
    /// UDP needs a tokio runtime with IO enabled on the calling thread (see [`UdpEndpoint`]);
    /// Zenoh works from any executor.
    fn poll_readable(&self, cx: &mut Context<'_>) -> Poll<io::Result<()>>;

    /// Datagrams the transport itself received and discarded, since the endpoint was made:
    /// Zenoh counts what its bounded queue dropped (the oldest, when full); UDP reports 0,
    /// since what the kernel drops when the socket's receive buffer is full is not seen
    /// by the socket (it is in `/proc/net/udp`'s `drops` column).
    fn dropped(&self) -> u64;
}

/// Wait until `t` has a datagram queued (see [`Transport::poll_readable`]); then
/// [`Transport::try_recv`] it. Cancel-safe: dropping the future loses nothing.
pub async fn readable<T: Transport + ?Sized>(t: &T) -> io::Result<()> {
    poll_fn(|cx| t.poll_readable(cx)).await
}

/// Either transport's endpoint behind one type, so that a service holds one `Endpoint`
/// whatever its configuration chose. It implements [`Transport`] by delegating.
#[derive(Debug)]
pub enum Endpoint {
    /// A UDP socket.
    Udp(UdpEndpoint),
    /// A Zenoh publisher and subscriber on a shared session.
    #[cfg(feature = "zenoh")]
    Zenoh(ZenohEndpoint),
}

impl From<UdpEndpoint> for Endpoint {
    fn from(e: UdpEndpoint) -> Self {
        Endpoint::Udp(e)
    }
}

#[cfg(feature = "zenoh")]
impl From<ZenohEndpoint> for Endpoint {
    fn from(e: ZenohEndpoint) -> Self {
        Endpoint::Zenoh(e)
    }
}

impl Endpoint {
    fn inner(&self) -> &dyn Transport {
        match self {
            Endpoint::Udp(u) => u,
            #[cfg(feature = "zenoh")]
            Endpoint::Zenoh(z) => z,
        }
    }
}

impl Transport for Endpoint {
    fn send(&self, datagram: &[u8]) -> io::Result<()> {
        self.inner().send(datagram)
    }
    fn reply(&self, to: &Peer, datagram: &[u8]) -> io::Result<()> {
        self.inner().reply(to, datagram)
    }
    fn try_recv(&self, buf: &mut [u8]) -> io::Result<Option<(usize, Peer)>> {
        self.inner().try_recv(buf)
    }
    fn recv_timeout(&self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<(usize, Peer)>> {
        self.inner().recv_timeout(buf, timeout)
    }
    fn poll_readable(&self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        self.inner().poll_readable(cx)
    }
    fn dropped(&self) -> u64 {
        self.inner().dropped()
    }
}

impl<T: Transport + ?Sized> Transport for std::sync::Arc<T> {
    fn send(&self, datagram: &[u8]) -> io::Result<()> {
        (**self).send(datagram)
    }
    fn reply(&self, to: &Peer, datagram: &[u8]) -> io::Result<()> {
        (**self).reply(to, datagram)
    }
    fn try_recv(&self, buf: &mut [u8]) -> io::Result<Option<(usize, Peer)>> {
        (**self).try_recv(buf)
    }
    fn recv_timeout(&self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<(usize, Peer)>> {
        (**self).recv_timeout(buf, timeout)
    }
    fn poll_readable(&self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        (**self).poll_readable(cx)
    }
    fn dropped(&self) -> u64 {
        (**self).dropped()
    }
}
