//! Who a request comes from, as the rate limits, the sign-in throttle and the
//! logs count it: the connection's peer, or, when the peer is a reverse proxy
//! the host trusts (`--trusted-proxy CIDR`), the address that proxy saw.
//!
//! A proxy appends the address it saw to `X-Forwarded-For`; anything to its
//! left was written by the client and may be forged. So the list is read
//! from the right, past every trusted proxy, and the first other address is
//! the client. A peer that is not trusted is the client, whatever it says.

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

use axum::extract::{ConnectInfo, Request, State};
use axum::http::HeaderMap;
use axum::middleware::Next;
use axum::response::Response;
use ipnet::IpNet;

use super::AppState;

/// The proxies whose `X-Forwarded-For` is believed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TrustedProxies(Vec<IpNet>);

impl TrustedProxies {
    /// From CIDRs ("10.0.0.0/8") or single addresses ("127.0.0.1"); empty items are none.
    pub fn parse<S: AsRef<str>>(items: &[S]) -> Result<Self, String> {
        items
            .iter()
            .filter(|s| !s.as_ref().trim().is_empty())
            .map(|s| {
                let s = s.as_ref().trim();
                s.parse::<IpNet>()
                    .or_else(|_| s.parse::<IpAddr>().map(IpNet::from))
                    .map_err(|_| format!("--trusted-proxy: '{s}' is not an address or a CIDR (like 10.0.0.0/8)"))
            })
            .collect::<Result<_, _>>()
            .map(TrustedProxies)
    }

    fn trusts(&self, addr: IpAddr) -> bool {
        let addr = canonical(addr);
        self.0.iter().any(|net| net.contains(&addr))
    }

    /// The client of a request from `peer` with these headers.
    pub fn client(&self, peer: IpAddr, headers: &HeaderMap) -> IpAddr {
        let peer = canonical(peer);
        if !self.trusts(peer) {
            return peer;
        }
        let forwarded: Vec<&str> = headers
            .get_all("x-forwarded-for")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .map(str::trim)
            .collect();
        let mut client = peer;
        for entry in forwarded.iter().rev() {
            // An entry that is no address ends the trust: the proxy wrote none such.
            let Some(addr) = parse_forwarded(entry) else { break };
            client = addr;
            if !self.trusts(addr) {
                break;
            }
        }
        client
    }
}

/// An `X-Forwarded-For` entry: an address, perhaps with a port ("1.2.3.4:5", "[::1]:5").
fn parse_forwarded(entry: &str) -> Option<IpAddr> {
    entry.parse::<IpAddr>().or_else(|_| entry.parse::<SocketAddr>().map(|s| s.ip())).ok().map(canonical)
}

/// An IPv4 address mapped into IPv6 is that IPv4 address.
fn canonical(addr: IpAddr) -> IpAddr {
    match addr {
        IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(addr, IpAddr::V4),
        v4 => v4,
    }
}

/// The client of a request, put in its extensions by [`remember`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientAddr(pub IpAddr);

/// Middleware, outermost: records each request's [`ClientAddr`] (requests
/// without a peer address, in tests through `oneshot`, get none).
pub async fn remember(State(state): State<Arc<AppState>>, mut request: Request, next: Next) -> Response {
    if let Some(ConnectInfo(peer)) = request.extensions().get::<ConnectInfo<SocketAddr>>().copied() {
        let client = state.trusted_proxies.client(peer.ip(), request.headers());
        request.extensions_mut().insert(ClientAddr(client));
    }
    next.run(request).await
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(xff: &[&str]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for v in xff {
            h.append("x-forwarded-for", HeaderValue::from_str(v).unwrap());
        }
        h
    }

    fn ip(s: &str) -> IpAddr {
        s.parse().unwrap()
    }

    #[test]
    fn only_a_trusted_peer_is_believed() {
        let none = TrustedProxies::default();
        assert_eq!(none.client(ip("10.0.0.5"), &headers(&["1.2.3.4"])), ip("10.0.0.5"), "no proxy trusted");
        let proxies = TrustedProxies::parse(&["10.0.0.0/8", "::1"]).unwrap();
        assert_eq!(proxies.client(ip("10.0.0.5"), &headers(&["1.2.3.4"])), ip("1.2.3.4"));
        assert_eq!(proxies.client(ip("192.0.2.9"), &headers(&["1.2.3.4"])), ip("192.0.2.9"), "an untrusted peer");
        assert_eq!(proxies.client(ip("10.0.0.5"), &HeaderMap::new()), ip("10.0.0.5"), "no header: the proxy itself");
    }

    #[test]
    fn the_list_is_read_from_the_right_past_trusted_proxies() {
        let proxies = TrustedProxies::parse(&["10.0.0.0/8"]).unwrap();
        // The client forged "6.6.6.6"; the first proxy saw 1.2.3.4; a second trusted proxy forwarded it.
        let h = headers(&["6.6.6.6, 1.2.3.4", "10.1.1.1"]);
        assert_eq!(proxies.client(ip("10.0.0.5"), &h), ip("1.2.3.4"));
        assert_eq!(proxies.client(ip("10.0.0.5"), &headers(&["garbage, 1.2.3.4:443"])), ip("1.2.3.4"));
        assert_eq!(proxies.client(ip("10.0.0.5"), &headers(&["1.2.3.4, garbage"])), ip("10.0.0.5"));
        assert_eq!(proxies.client(ip("::ffff:10.0.0.5"), &headers(&["[2001:db8::1]:80"])), ip("2001:db8::1"));
    }

    #[test]
    fn bad_cidrs_are_named() {
        let e = TrustedProxies::parse(&["10.0.0.0/33"]).unwrap_err();
        assert!(e.contains("10.0.0.0/33"), "{e}");
        assert!(TrustedProxies::parse(&["127.0.0.1", "fd00::/8"]).is_ok());
        assert_eq!(TrustedProxies::parse(&[""]).unwrap(), TrustedProxies::default(), "an empty variable: none");
    }
}
