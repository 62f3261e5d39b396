//! Where the page listens: `ADDR:PORT`, ADDR an IP address, a host name, or a network
//! interface's name (`usb0:8080`: the interface's IPv4 address, for the USB gadget link), the
//! interface read from the kernel's list (`getifaddrs`).

use std::net::{Ipv4Addr, SocketAddr, ToSocketAddrs};

/// Why a listen address does not resolve.
#[derive(Debug, thiserror::Error)]
pub enum ResolveError {
    #[error("`{spec}` is not ADDR:PORT")]
    NotAddrPort { spec: String },
    #[error("`{spec}`: the port must be 0 to 65535")]
    Port { spec: String },
    #[error("`{spec}`: {source}")]
    Lookup { spec: String, source: std::io::Error },
    #[error("`{spec}`: no IPv4 address (is the interface up?)")]
    NoIpv4 { spec: String },
}

/// Resolves `ADDR:PORT` to the IPv4 addresses to bind.
pub fn resolve(spec: &str) -> Result<Vec<SocketAddr>, ResolveError> {
    if let Ok(a) = spec.parse::<SocketAddr>() {
        return Ok(vec![a]);
    }
    let (host, port) = spec.rsplit_once(':').ok_or_else(|| ResolveError::NotAddrPort { spec: spec.to_owned() })?;
    let port: u16 = port.parse().map_err(|_| ResolveError::Port { spec: spec.to_owned() })?;
    if let Some(ip) = interface_ipv4(host) {
        return Ok(vec![SocketAddr::from((ip, port))]);
    }
    let found: Vec<SocketAddr> = (host, port)
        .to_socket_addrs()
        .map_err(|source| ResolveError::Lookup { spec: spec.to_owned(), source })?
        .filter(SocketAddr::is_ipv4)
        .collect();
    if found.is_empty() {
        return Err(ResolveError::NoIpv4 { spec: spec.to_owned() });
    }
    Ok(found)
}

/// The first IPv4 address of the network interface `name`, if it exists and has one.
fn interface_ipv4(name: &str) -> Option<Ipv4Addr> {
    let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs fills `list` with a linked list we free below with freeifaddrs; every
    // pointer is checked for null before it is read.
    unsafe {
        if libc::getifaddrs(&mut list) != 0 {
            return None;
        }
        let mut found = None;
        let mut cur = list;
        while !cur.is_null() {
            let ifa = &*cur;
            if !ifa.ifa_addr.is_null()
                && i32::from((*ifa.ifa_addr).sa_family) == libc::AF_INET
                && std::ffi::CStr::from_ptr(ifa.ifa_name).to_bytes() == name.as_bytes()
            {
                let sin = &*(ifa.ifa_addr as *const libc::sockaddr_in);
                found = Some(Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr)));
                break;
            }
            cur = ifa.ifa_next;
        }
        libc::freeifaddrs(list);
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interfaces_resolve_by_name() {
        assert_eq!(resolve("lo:8080").unwrap(), vec!["127.0.0.1:8080".parse().unwrap()]);
        assert_eq!(resolve("127.0.0.1:9").unwrap(), vec!["127.0.0.1:9".parse().unwrap()]);
        assert!(matches!(resolve("lo:99999"), Err(ResolveError::Port { .. })));
        let e = resolve("8080").unwrap_err();
        assert_eq!(e.to_string(), "`8080` is not ADDR:PORT");
    }
}
