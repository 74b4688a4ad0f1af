//! Issue 18, defect 4, over ROS 2: what RustDDS does with fragments of samples nobody
//! discovered. Its own test binary (one process, one node, nothing else running in it), because
//! the contract is about this process's memory: RSS is read from /proc/self/status.
//!
//! `cargo test -p tests --test dds_reassembly -- --nocapture` prints what it measured.

use std::time::Duration;

use policy_node::controller::ControllerConfig;
use tests::{rss_kib, shipped_policy, Ros2PolicyTask};

/// One RTPS message: a DATA_FRAG from the SPDP writer of participant `prefix` to the SPDP
/// reader, first fragment of a sample announced as `sample_size` bytes (1,080 bytes in all,
/// as in the reproduction). Written from the RTPS 2.5 specification (8.3.3, 9.4.5.16).
fn data_frag(prefix: [u8; 12], sample_size: u32) -> Vec<u8> {
    let mut m = b"RTPS".to_vec();
    m.extend_from_slice(&[2, 4, 0x01, 0x99]); // protocol 2.4, a vendor id
    m.extend_from_slice(&prefix);
    let fragment = vec![0u8; 1024];
    let body_len = 4 + 28 + fragment.len();
    m.push(0x16); // DATA_FRAG
    m.push(0x01); // little endian
    m.extend_from_slice(&(body_len as u16).to_le_bytes());
    m.extend_from_slice(&0u16.to_le_bytes()); // extra flags
    m.extend_from_slice(&28u16.to_le_bytes()); // octets to inline QoS
    m.extend_from_slice(&[0x00, 0x01, 0x00, 0xc7]); // reader: SPDP builtin participant reader
    m.extend_from_slice(&[0x00, 0x01, 0x00, 0xc2]); // writer: SPDP builtin participant writer
    m.extend_from_slice(&0i32.to_le_bytes()); // writer sequence number, high
    m.extend_from_slice(&1u32.to_le_bytes()); // low
    m.extend_from_slice(&1u32.to_le_bytes()); // fragment starting number
    m.extend_from_slice(&1u16.to_le_bytes()); // fragments in this submessage
    m.extend_from_slice(&(fragment.len() as u16).to_le_bytes()); // fragment size
    m.extend_from_slice(&sample_size.to_le_bytes());
    m.extend_from_slice(&fragment);
    m
}

/// A raw IPv4/UDP datagram from `src` to 127.0.0.1:`port`: "another host" on a machine with
/// only loopback.
fn send_from(src: std::net::Ipv4Addr, port: u16, payload: &[u8]) {
    transport::loopback_filter::send_udp_from(src, port, payload).expect("raw datagram");
}

/// Defect 4: RustDDS binds 0.0.0.0 and its fragment assembler allocated and zero-filled
/// whatever size the first fragment announced, from any sender, before discovery. The
/// sockets stay bound to 0.0.0.0 (checked in /proc/net/udp), but a kernel filter now drops
/// every datagram from outside 127.0.0.0/8: announcements of 4 × 64 MiB "from another host"
/// leave memory flat. From this host the patched RustDDS (third_party/rustdds.patch) drops
/// an announcement over 16 MiB and holds at most 64 MiB for all incomplete samples: 8 × 1 GiB
/// and then 16 × 16 MiB from 127.0.0.1 grow memory by at most that budget. The 16 MiB ones
/// are the control: they are allocated (memory grows by at least 32 MiB), so the datagrams
/// reach the assembler and the flat figures mean something.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dds_fragment_reassembly_is_bounded() {
    const DOMAIN: u16 = 63;
    let config = ControllerConfig {
        timeout: Some(Duration::from_millis(2000)),
        ..ControllerConfig::default()
    };
    let node = Ros2PolicyTask::start(
        &tests::ros2_args(DOMAIN),
        "",
        &shipped_policy(),
        config,
        None,
    );
    let spdp = 7400 + 250 * DOMAIN;
    let ours = transport::loopback_filter::udp_sockets().unwrap();
    let bound: Vec<String> = ours.iter().map(|s| s.local.to_string()).collect();
    println!("this process's UDP sockets: {bound:?}");
    assert!(
        ours.iter()
            .any(|s| s.local.port() == spdp && s.local.ip().is_unspecified()),
        "RustDDS's SPDP socket on 0.0.0.0:{spdp}"
    );
    // Each of the participant's listeners on this domain's ports (SPDP and user traffic,
    // multicast and unicast) is bound to the loopback device as well (`SO_BINDTODEVICE`;
    // `ss -uan` shows 0.0.0.0%lo).
    let domain_ports = spdp..spdp + 250;
    let listeners: Vec<_> = ours
        .iter()
        .filter(|s| domain_ports.contains(&s.local.port()))
        .collect();
    assert!(listeners.len() >= 4, "{listeners:?}");
    for s in &listeners {
        assert_eq!(
            transport::loopback_filter::bound_device(s.fd)
                .unwrap()
                .as_deref(),
            Some("lo"),
            "{}",
            s.local
        );
    }
    let attack = |src: std::net::Ipv4Addr, first: u8, count: u8, size: u32| {
        for i in 0..count {
            let mut prefix = [0x5a; 12];
            prefix[0] = first;
            prefix[1] = i;
            send_from(src, spdp, &data_frag(prefix, size));
        }
    };
    let settle = || std::thread::sleep(Duration::from_millis(500));
    settle();
    let before = rss_kib();
    attack(std::net::Ipv4Addr::new(192, 0, 2, 7), 1, 4, 64 << 20);
    settle();
    let from_elsewhere = rss_kib();
    attack(std::net::Ipv4Addr::LOCALHOST, 2, 8, 1 << 30);
    settle();
    let oversized = rss_kib();
    attack(std::net::Ipv4Addr::LOCALHOST, 3, 16, 16 << 20);
    settle();
    let within_cap = rss_kib();
    let counters = node.stop().await;
    println!(
        "RSS {before} KiB; after 4 × 64 MiB announcements from 192.0.2.7: {from_elsewhere} \
         KiB; after 8 × 1 GiB from 127.0.0.1: {oversized} KiB; after 16 × 16 MiB from \
         127.0.0.1: {within_cap} KiB; counters {counters:?}"
    );
    assert!(
        from_elsewhere < before + 32 * 1024,
        "datagrams from another host grew RSS from {before} to {from_elsewhere} KiB"
    );
    assert!(
        oversized < from_elsewhere + 32 * 1024,
        "announcements over the 16 MiB sample cap grew RSS from {from_elsewhere} to \
         {oversized} KiB"
    );
    assert!(
        within_cap < oversized + (64 + 16) * 1024,
        "16 × 16 MiB announcements grew RSS past the 64 MiB reassembly budget: {oversized} \
         → {within_cap} KiB"
    );
    assert!(
        within_cap > oversized + 32 * 1024,
        "the control did not allocate: the attack packets are not what RustDDS takes"
    );
}
