//! Confines the UDP sockets RustDDS opens to loopback senders (issue 18, defect 4).
//!
//! RustDDS 0.15 binds every listener to `0.0.0.0` (hard-coded in its `DomainParticipant`;
//! `with_only_networks` governs what is advertised, not what is accepted) and has no option for
//! the bind address. We do not patch it. Instead, once a participant is built, each wildcard
//! IPv4 UDP socket it opened (found as the new `socket:[inode]` entries of `/proc/self/fd`,
//! matched against `/proc/net/udp`) gets a classic BPF socket filter (`SO_ATTACH_FILTER`) that
//! keeps only datagrams whose IPv4 source is in 127.0.0.0/8 and drops the rest in the kernel,
//! before RustDDS reads anything, so a datagram from another host never reaches its parser or
//! its fragment assembler. Each is also bound to the loopback device (`SO_BINDTODEVICE` `lo`),
//! so the kernel delivers to it only what arrived on `lo` and sends from it only through `lo`.
//! The sockets stay bound to the address `0.0.0.0` (what `/proc/net/udp` shows; `ss -uan` shows
//! `0.0.0.0%lo`): the address is chosen inside RustDDS before we see the socket. What changes is
//! what they accept. A process on the same host can still send to them, and RustDDS's fragment
//! reassembly stays uncapped for it (see docs/decisions/006-dds-binding.md and
//! docs/decisions/010-zenoh-security.md).
//!
//! Linux only (`/proc`, socket filters); elsewhere [`confine_new_sockets`] reports that it
//! could not confine anything and the caller refuses to start without `--ros-all-interfaces`.

use std::collections::HashSet;

/// A UDP socket of this process, from `/proc/net/udp`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdpSocket {
    pub inode: u64,
    /// The bound IPv4 address (`0.0.0.0`: every interface) and port.
    pub local: std::net::SocketAddrV4,
    /// The file descriptor of this process that holds it.
    pub fd: i32,
}

/// The IPv4 UDP sockets this process holds, with their file descriptors.
pub fn udp_sockets() -> std::io::Result<Vec<UdpSocket>> {
    let mut fds = std::collections::HashMap::new();
    for entry in std::fs::read_dir("/proc/self/fd")? {
        let entry = entry?;
        let Ok(target) = std::fs::read_link(entry.path()) else {
            continue; // closed since the listing
        };
        let target = target.to_string_lossy();
        if let Some(inode) = target
            .strip_prefix("socket:[")
            .and_then(|s| s.strip_suffix(']'))
            .and_then(|s| s.parse::<u64>().ok())
        {
            if let Ok(fd) = entry.file_name().to_string_lossy().parse::<i32>() {
                fds.insert(inode, fd);
            }
        }
    }
    let table = std::fs::read_to_string("/proc/net/udp")?;
    Ok(parse_udp_table(&table)
        .into_iter()
        .filter_map(|(local, inode)| fds.get(&inode).map(|&fd| UdpSocket { inode, local, fd }))
        .collect())
}

/// `(local address, inode)` of each line of a `/proc/net/udp` table.
fn parse_udp_table(table: &str) -> Vec<(std::net::SocketAddrV4, u64)> {
    table
        .lines()
        .skip(1)
        .filter_map(|line| {
            let cols: Vec<&str> = line.split_whitespace().collect();
            let (addr, port) = cols.get(1)?.split_once(':')?;
            // The kernel prints the network-order address as a host-order u32 in hex.
            let ip = std::net::Ipv4Addr::from(u32::from_str_radix(addr, 16).ok()?.to_ne_bytes());
            let port = u16::from_str_radix(port, 16).ok()?;
            let inode = cols.get(9)?.parse().ok()?;
            Some((std::net::SocketAddrV4::new(ip, port), inode))
        })
        .collect()
}

/// The inodes of the UDP sockets this process holds now (to tell which ones a participant
/// opens).
pub fn udp_inodes() -> HashSet<u64> {
    udp_sockets()
        .map(|v| v.into_iter().map(|s| s.inode).collect())
        .unwrap_or_default()
}

/// The loopback device (Linux names it `lo`).
pub const LOOPBACK_DEVICE: &str = "lo";

/// The filter: keep a datagram whose IPv4 source address is 127.x.x.x, drop any other.
#[cfg(target_os = "linux")]
fn loopback_program() -> [libc::sock_filter; 4] {
    // Classic BPF; `SKF_NET_OFF` addresses the IP header (the source at byte 12), loaded in
    // network order, so 127.0.0.0/8 is 0x7f in the top byte.
    const SKF_NET_OFF: u32 = (-0x100000i32) as u32;
    let op = |code: u32, jt: u8, jf: u8, k: u32| libc::sock_filter {
        code: code as u16,
        jt,
        jf,
        k,
    };
    [
        op(
            libc::BPF_LD | libc::BPF_W | libc::BPF_ABS,
            0,
            0,
            SKF_NET_OFF + 12,
        ),
        op(
            libc::BPF_ALU | libc::BPF_AND | libc::BPF_K,
            0,
            0,
            0xff00_0000,
        ),
        // Loopback: fall through to accept; otherwise jump over it to drop.
        op(
            libc::BPF_JMP | libc::BPF_JEQ | libc::BPF_K,
            0,
            1,
            0x7f00_0000,
        ),
        op(libc::BPF_RET | libc::BPF_K, 0, 0, u32::MAX),
    ]
}

/// Attaches the loopback-only filter to the socket `fd` (which the caller keeps open).
#[cfg(target_os = "linux")]
pub fn attach(fd: i32) -> std::io::Result<()> {
    let mut program = loopback_program().to_vec();
    program.push(libc::sock_filter {
        code: (libc::BPF_RET | libc::BPF_K) as u16,
        jt: 0,
        jf: 0,
        k: 0,
    });
    let fprog = libc::sock_fprog {
        len: program.len() as u16,
        filter: program.as_mut_ptr(),
    };
    // SAFETY: `fprog` points at `program`, alive for the call; the kernel copies the program.
    // `fd` is a socket this process holds (listed in /proc/self/fd a moment ago); on any other
    // descriptor the call fails with an error and changes nothing.
    let rc = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_ATTACH_FILTER,
            (&fprog as *const libc::sock_fprog).cast(),
            std::mem::size_of::<libc::sock_fprog>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Binds the socket `fd` to the network device `device` (`SO_BINDTODEVICE`): the kernel then
/// delivers to it only datagrams that arrived on that device, and it sends only through it.
/// The bound address stays what it was (`0.0.0.0` for RustDDS's sockets; `ss -uan` shows
/// `0.0.0.0%lo:PORT`). Unprivileged since Linux 5.7 for a socket not yet bound to a device;
/// before that it needs CAP_NET_RAW.
#[cfg(target_os = "linux")]
pub fn bind_to_device(fd: i32, device: &str) -> std::io::Result<()> {
    // SAFETY: the pointer and length describe `device`'s bytes, alive for the call; on a
    // descriptor that is not a socket the call fails and changes nothing.
    let rc = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_BINDTODEVICE,
            device.as_ptr().cast(),
            device.len() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The device the socket `fd` is bound to (`SO_BINDTODEVICE`), `None` for none.
#[cfg(target_os = "linux")]
pub fn bound_device(fd: i32) -> std::io::Result<Option<String>> {
    let mut name = [0u8; libc::IFNAMSIZ];
    let mut len = name.len() as libc::socklen_t;
    // SAFETY: the kernel writes at most `len` bytes into `name` and updates `len`.
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_BINDTODEVICE,
            name.as_mut_ptr().cast(),
            &mut len,
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let name = &name[..(len as usize).min(name.len())];
    let name = name.split(|&b| b == 0).next().unwrap_or_default();
    Ok((!name.is_empty()).then(|| String::from_utf8_lossy(name).into_owned()))
}

#[cfg(not(target_os = "linux"))]
pub fn bind_to_device(_fd: i32, _device: &str) -> std::io::Result<()> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "SO_BINDTODEVICE is Linux only",
    ))
}

#[cfg(not(target_os = "linux"))]
pub fn bound_device(_fd: i32) -> std::io::Result<Option<String>> {
    Ok(None)
}

#[cfg(not(target_os = "linux"))]
pub fn attach(_fd: i32) -> std::io::Result<()> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "socket filters are Linux only",
    ))
}

/// Confines every wildcard-bound UDP socket this process opened since `before` (a snapshot of
/// [`udp_inodes`]) to loopback senders, and binds it to the loopback device `lo` as well
/// ([`bind_to_device`]: then it neither takes nor sends a datagram through any other device);
/// returns the sockets it confined. An error when one of them could not be filtered, or none
/// was found (the caller then refuses to run). The device binding is a second fence: where the
/// kernel refuses it (before Linux 5.7 without CAP_NET_RAW) a warning says so and the filter
/// alone keeps other hosts out.
pub fn confine_new_sockets(before: &HashSet<u64>) -> anyhow::Result<Vec<UdpSocket>> {
    let sockets = udp_sockets().map_err(|e| anyhow::anyhow!("listing UDP sockets: {e}"))?;
    let new: Vec<UdpSocket> = sockets
        .into_iter()
        .filter(|s| !before.contains(&s.inode) && s.local.ip().is_unspecified())
        .collect();
    if new.is_empty() {
        anyhow::bail!("found no UDP socket of the DDS participant to confine to loopback");
    }
    for s in &new {
        attach(s.fd).map_err(|e| {
            anyhow::anyhow!("confining DDS socket {} to loopback senders: {e}", s.local)
        })?;
        if let Err(e) = bind_to_device(s.fd, LOOPBACK_DEVICE) {
            tracing::warn!(
                "DDS socket {} not bound to device {LOOPBACK_DEVICE} ({e}); its loopback \
                 filter still drops other hosts' datagrams",
                s.local
            );
        }
    }
    Ok(new)
}

/// Tests only (feature `testing`): a raw IPv4/UDP datagram from `src` to 127.0.0.1:`port`
/// (needs CAP_NET_RAW, as root in the test's network namespace): how a test on one machine
/// sends "from another host".
#[cfg(any(test, feature = "testing"))]
pub fn send_udp_from(src: std::net::Ipv4Addr, port: u16, payload: &[u8]) -> std::io::Result<()> {
    let fd = unsafe { libc::socket(libc::AF_INET, libc::SOCK_RAW, libc::IPPROTO_RAW) };
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let total = 20 + 8 + payload.len();
    let mut p = Vec::with_capacity(total);
    p.extend_from_slice(&[
        0x45,
        0,
        (total >> 8) as u8,
        total as u8,
        0,
        0,
        0x40,
        0,
        64,
        17,
        0,
        0,
    ]);
    p.extend_from_slice(&src.octets());
    p.extend_from_slice(&std::net::Ipv4Addr::LOCALHOST.octets());
    p.extend_from_slice(&40000u16.to_be_bytes());
    p.extend_from_slice(&port.to_be_bytes());
    p.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
    p.extend_from_slice(&[0, 0]); // no UDP checksum (allowed over IPv4)
    p.extend_from_slice(payload);
    let to = libc::sockaddr_in {
        sin_family: libc::AF_INET as libc::sa_family_t,
        sin_port: 0,
        sin_addr: libc::in_addr {
            s_addr: u32::from_ne_bytes(std::net::Ipv4Addr::LOCALHOST.octets()),
        },
        sin_zero: [0; 8],
    };
    let rc = unsafe {
        libc::sendto(
            fd,
            p.as_ptr().cast(),
            p.len(),
            0,
            (&to as *const libc::sockaddr_in).cast(),
            std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
        )
    };
    let err = std::io::Error::last_os_error();
    unsafe { libc::close(fd) };
    if rc < 0 {
        Err(err)
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket as StdUdp};
    use std::os::fd::AsRawFd;
    use std::time::Duration;

    #[test]
    fn the_udp_table_is_parsed() {
        let table = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops\n\
                     \x20 12: 00000000:1CE8 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 41234 2 0000000000000000 0\n\
                     \x20 13: 0100007F:1CF2 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 41235 2 0000000000000000 0\n";
        assert_eq!(
            parse_udp_table(table),
            vec![
                (SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 7400), 41234),
                (SocketAddrV4::new(Ipv4Addr::LOCALHOST, 7410), 41235),
            ]
        );
    }

    fn received(sock: &StdUdp) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut buf = [0u8; 64];
        while let Ok((n, _)) = sock.recv_from(&mut buf) {
            out.push(buf[..n].to_vec());
        }
        out
    }

    /// The filter on a socket bound to 0.0.0.0: a datagram from 127.0.0.1 arrives, one from
    /// another address does not; the same two on an unfiltered socket both arrive (so the
    /// spoofed datagram really is delivered, and the filter is what drops it).
    #[test]
    fn a_filtered_wildcard_socket_takes_only_loopback_senders() {
        let bind = |filtered: bool| {
            let s = StdUdp::bind("0.0.0.0:0").unwrap();
            s.set_read_timeout(Some(Duration::from_millis(200)))
                .unwrap();
            if filtered {
                attach(s.as_raw_fd()).unwrap();
            }
            s
        };
        let (plain, filtered) = (bind(false), bind(true));
        let port = |s: &StdUdp| s.local_addr().unwrap().port();
        for s in [&plain, &filtered] {
            let sender = StdUdp::bind("127.0.0.1:0").unwrap();
            sender.send_to(b"loopback", ("127.0.0.1", port(s))).unwrap();
            if let Err(e) = super::send_udp_from(Ipv4Addr::new(192, 0, 2, 7), port(s), b"elsewhere")
            {
                panic!("raw socket (run as root in a network namespace, like CI): {e}");
            }
        }
        let mut got_plain = received(&plain);
        got_plain.sort();
        assert_eq!(got_plain, vec![b"elsewhere".to_vec(), b"loopback".to_vec()]);
        assert_eq!(received(&filtered), vec![b"loopback".to_vec()]);
        // And /proc/net/udp lists both, bound to every interface, with our descriptors.
        let listed = udp_sockets().unwrap();
        for s in [&plain, &filtered] {
            assert!(listed.iter().any(|l| l.fd == s.as_raw_fd()
                && l.local == SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, port(s))));
        }

        // Only sockets opened after the snapshot, and only wildcard ones, are confined (the
        // other tests of this crate open no UDP socket).
        let before = udp_inodes();
        let local = StdUdp::bind("127.0.0.1:0").unwrap();
        assert!(confine_new_sockets(&before).is_err(), "nothing to confine");
        let new = StdUdp::bind("0.0.0.0:0").unwrap();
        let confined = confine_new_sockets(&before).unwrap();
        let fds: Vec<i32> = confined.iter().map(|c| c.fd).collect();
        assert_eq!(fds, vec![new.as_raw_fd()], "not {:?}", local.as_raw_fd());
        // Also bound to the loopback device (the other socket is not), and still reachable
        // from loopback.
        assert_eq!(
            bound_device(new.as_raw_fd()).unwrap().as_deref(),
            Some("lo")
        );
        assert_eq!(bound_device(local.as_raw_fd()).unwrap(), None);
        new.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let sender = StdUdp::bind("127.0.0.1:0").unwrap();
        sender
            .send_to(b"still", ("127.0.0.1", new.local_addr().unwrap().port()))
            .unwrap();
        let mut buf = [0u8; 16];
        let (n, _) = new.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"still");
    }

    /// `SO_BINDTODEVICE` on a wildcard socket, as [`confine_new_sockets`] does: the kernel
    /// reports the device, and a socket bound to a device that does not exist is refused.
    #[test]
    fn a_socket_bound_to_the_loopback_device_reports_it() {
        let s = StdUdp::bind("0.0.0.0:0").unwrap();
        assert_eq!(bound_device(s.as_raw_fd()).unwrap(), None);
        bind_to_device(s.as_raw_fd(), LOOPBACK_DEVICE).unwrap();
        assert_eq!(bound_device(s.as_raw_fd()).unwrap().as_deref(), Some("lo"));
        assert!(bind_to_device(s.as_raw_fd(), "no-such-dev0").is_err());
    }
}
