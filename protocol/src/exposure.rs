//! [`check_exposure`]: without a key, datagrams stay on this machine.
//!
//! A datagram without a key carries only a CRC-32, which anyone who can reach the socket can
//! forge: a StateEstimate that moves the car, a Command that drives it. So every service
//! refuses to bind to, or send to, an address that is not a loopback address (127.0.0.0/8,
//! `::1`) unless it has a key, or the user says `--insecure` (and is then warned once, at
//! start). `0.0.0.0` and `::` (every interface) are not loopback.

use std::net::SocketAddr;

/// How a service may use an address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exposure {
    /// A loopback address, or a keyed service: nothing to say.
    Safe,
    /// Not loopback, no key, `--insecure` given: go on, but warn once.
    Insecure,
}

/// The refusal: `what` (e.g. `"net.listen"`) is not loopback and there is no key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{what} = {addr} is not a loopback address and no key is set: anyone who can reach it \
     could forge datagrams (CRC-32 only detects damage). Set a key (key_file), use \
     127.0.0.1, or pass --insecure to accept the risk"
)]
pub struct ExposureError {
    /// The setting or flag that names the address.
    pub what: String,
    /// The address.
    pub addr: SocketAddr,
}

/// Whether a service with (`keyed`) or without a key may bind to or send to `addr`, named by
/// `what` in the error; `insecure` is the user's `--insecure`.
pub fn check_exposure(
    what: &str,
    addr: SocketAddr,
    keyed: bool,
    insecure: bool,
) -> Result<Exposure, ExposureError> {
    if keyed || addr.ip().is_loopback() {
        Ok(Exposure::Safe)
    } else if insecure {
        Ok(Exposure::Insecure)
    } else {
        Err(ExposureError {
            what: what.to_string(),
            addr,
        })
    }
}

/// Every address of a service checked at once: `Ok(true)` when one is insecure (the caller
/// warns once), the first refusal otherwise.
pub fn check_all_exposures(
    addrs: &[(&str, SocketAddr)],
    keyed: bool,
    insecure: bool,
) -> Result<bool, ExposureError> {
    let mut any = false;
    for (what, addr) in addrs {
        any |= check_exposure(what, *addr, keyed, insecure)? == Exposure::Insecure;
    }
    Ok(any)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn loopback_or_a_key_is_safe_anything_else_needs_insecure() {
        for addr in ["127.0.0.1:7702", "127.3.4.5:1", "[::1]:7702"] {
            assert_eq!(
                check_exposure("x", a(addr), false, false),
                Ok(Exposure::Safe)
            );
        }
        for addr in ["0.0.0.0:7702", "192.168.1.20:7701", "[::]:1", "10.0.0.1:5"] {
            let e = check_exposure("net.listen", a(addr), false, false).unwrap_err();
            assert!(e.to_string().contains("net.listen") && e.to_string().contains(addr));
            assert_eq!(
                check_exposure("x", a(addr), true, false),
                Ok(Exposure::Safe)
            );
            assert_eq!(
                check_exposure("x", a(addr), false, true),
                Ok(Exposure::Insecure)
            );
        }
        let both = [
            ("net.listen", a("127.0.0.1:1")),
            ("--send-to", a("10.0.0.2:2")),
        ];
        assert!(check_all_exposures(&both, false, false).is_err());
        assert_eq!(check_all_exposures(&both, false, true), Ok(true));
        assert_eq!(check_all_exposures(&both[..1], false, true), Ok(false));
    }
}
