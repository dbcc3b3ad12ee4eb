//! Live input: lidar packets from a UDP port, and replay of a capture's packets at their
//! recorded pace.

use crate::error::{Error, Result};
use crate::frame::{Frame, FrameAssembler};
use crate::metadata::SensorInfo;
use crate::{Stats, pcap};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// A UDP socket receiving one sensor's lidar packets.
#[derive(Debug)]
pub struct UdpSource {
    socket: UdpSocket,
    buf: Vec<u8>,
}

impl UdpSource {
    /// Binds `addr` (e.g. `0.0.0.0:7502`, or port 0 for any free port); `timeout` bounds
    /// each receive.
    pub fn bind(addr: SocketAddr, timeout: Duration) -> Result<Self> {
        let io = |e| Error::Io { path: addr.to_string().into(), source: e };
        let socket = UdpSocket::bind(addr).map_err(io)?;
        socket.set_read_timeout(Some(timeout.max(Duration::from_millis(1)))).map_err(io)?;
        Ok(UdpSource { socket, buf: vec![0; 65_536] })
    }

    /// The bound address (to learn the port after binding port 0).
    pub fn local_addr(&self) -> Result<SocketAddr> {
        self.socket.local_addr().map_err(|e| Error::Io { path: "udp socket".into(), source: e })
    }

    /// The next datagram, or `None` when the timeout passed without one.
    pub fn recv(&mut self) -> Result<Option<&[u8]>> {
        match self.socket.recv_from(&mut self.buf) {
            Ok((n, _)) => Ok(Some(&self.buf[..n])),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => Ok(None),
            Err(e) => Err(Error::Io { path: "udp socket".into(), source: e }),
        }
    }

    /// Receives until `frames` frames are finished or `idle` passes with no packet;
    /// calls `on_frame` for each finished frame (complete or partial).
    pub fn run(
        &mut self,
        info: &SensorInfo,
        frames: usize,
        idle: Duration,
        mut on_frame: impl FnMut(Frame),
    ) -> Result<Stats> {
        let mut asm = FrameAssembler::new(info.clone());
        let mut stats = Stats::default();
        let mut done = 0;
        let mut last = Instant::now();
        while done < frames {
            let Some(p) = self.recv()? else {
                if last.elapsed() >= idle {
                    break;
                }
                continue;
            };
            last = Instant::now();
            if p.len() == IMU_PACKET_SIZE {
                continue;
            }
            match asm.push(p) {
                Ok(Some(f)) => {
                    stats.tally(&f);
                    done += 1;
                    on_frame(f);
                }
                Ok(None) => stats.packets += 1,
                Err(e) => stats.count(&e),
            }
        }
        if done < frames
            && let Some(f) = asm.flush()
        {
            stats.tally(&f);
            on_frame(f);
        }
        Ok(stats)
    }
}

/// Size of an Ouster IMU packet (skipped on the lidar stream).
pub const IMU_PACKET_SIZE: usize = 48;

/// Sends a capture's lidar packets to `to`, at the recorded pace scaled by `speed`
/// (1.0 = real time; `None` = as fast as the receiver keeps up, with a short pause per
/// packet so a local socket buffer does not overflow). Returns the packets sent.
pub fn replay_pcap_to(capture: &[u8], src: &str, to: SocketAddr, speed: Option<f64>) -> Result<usize> {
    let (grams, _) = pcap::datagrams(capture, src)?;
    let io = |e| Error::Io { path: to.to_string().into(), source: e };
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(io)?;
    let start = Instant::now();
    let t0 = grams.first().map_or(0, |g| g.time_ns);
    let mut sent = 0;
    for g in grams.iter().filter(|g| g.payload.len() != IMU_PACKET_SIZE) {
        match speed {
            Some(s) if s > 0.0 => {
                // A packet stamped before the first (a capture whose clock stepped back)
                // is due at once: its offset saturates at 0 instead of wrapping to centuries.
                let offset_s = g.time_ns.saturating_sub(t0) as f64 * 1e-9 / s;
                let due = Duration::try_from_secs_f64(offset_s).map_err(|_| Error::Io {
                    path: src.to_owned().into(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        format!("replay speed {s}: a packet {offset_s:.3e} s into the capture cannot be scheduled"),
                    ),
                })?;
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            _ => std::thread::sleep(Duration::from_micros(200)),
        }
        sock.send_to(&g.payload, to).map_err(io)?;
        sent += 1;
    }
    Ok(sent)
}
