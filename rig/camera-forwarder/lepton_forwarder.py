#!/usr/bin/env python3
"""Camera forwarder for the plate rig: FLIR Lepton 2.x (80 x 60) over VoSPI -> rig protocol v1.

Reads frames from the Lepton's SPI video port on a Raspberry Pi and serves them as the TCP
camera stream of shared/spec/rig-protocol.md ("Camera stream"): a 24-byte little-endian header
(magic PLT1, W, H, frame_id, t_capture_us, flags, fpa_temp_ck) and W*H u16 pixels in TLinear
centikelvin. Newest-frame semantics: a slow client skips frames, nothing is queued for it.

    python3 lepton_forwarder.py                      # Lepton on /dev/spidev0.0, port 5995
    python3 lepton_forwarder.py --telemetry footer   # camera has telemetry enabled (as footer)
    python3 lepton_forwarder.py --fake               # synthetic gradient, no camera needed
    python3 lepton_forwarder.py --self-test          # runs test_forwarder.py beside this file

Standard library only, plus `spidev` on the Pi (imported only when reading a real camera).
Lepton facts below cite the FLIR Lepton Engineering Datasheet, document 500-0659-00-09 rev. 203
("DS" below, section 4.2 VoSPI and the Telemetry Modes tables); the same layouts are used by
FLIR's SDK and the public Lepton drivers. A Lepton 3.x (160 x 120) sends each frame as 4 segments
of 60 packets: this forwarder reads the 80 x 60 framing only and warns if it sees segments.
"""
import argparse
import array
import binascii
import logging
import math
import socket
import struct
import sys
import threading
import time

log = logging.getLogger("lepton_forwarder")

# ---- wire format (rig-protocol.md, "Camera stream") -------------------------------------------
MAGIC = b"PLT1"
HEADER = struct.Struct("<4sHHIQHH")  # magic, W, H, frame_id, t_capture_us, flags, fpa_temp_ck
DEFAULT_PORT = 5995
FFC_IMMINENT, FFC_IN_PROGRESS, FFC_FINISHED, TELEMETRY_VALID = 1, 2, 4, 8
WIDTH, HEIGHT = 80, 60


def encode_header(width, height, frame_id, t_capture_us, flags, fpa_temp_ck):
    """The 24-byte message header; frame_id wraps at 2**32 as the u32 of the spec."""
    return HEADER.pack(MAGIC, width, height, frame_id & 0xFFFFFFFF, t_capture_us, flags, fpa_temp_ck)


# ---- VoSPI (DS 4.2.2) ---------------------------------------------------------------------------
# A packet is 164 bytes: 2-byte ID (big-endian; "a 12-bit packet number ... the leading 4 bits are
# reserved"), 2-byte CRC, then 160 bytes = 80 big-endian u16 (one image row in Raw14 mode, or one
# telemetry row). 60 packets a frame, 63 with telemetry (DS table 10); telemetry is off by default.
PACKET_LEN = 164
RESYNC_S = 0.2  # "deassert /CS and idle SCLK for at least 5 frame periods (>185 ms)"


def vospi_crc(packet):
    """CRC of a VoSPI packet as DS 4.2.2.1 defines it: polynomial x^16+x^12+x^5+x^0 "calculated
    over the entire packet ... the four most-significant bits of the ID and all sixteen bits of
    the CRC are set to zero"; initial value 0. binascii.crc_hqx is exactly that polynomial, MSB first (CRC-16/XMODEM); FLIR's
    SDK CalcCRC16Bytes (table ccitt_16Table, crc = 0) computes the same."""
    head = binascii.crc_hqx(bytes((packet[0] & 0x0F, packet[1], 0, 0)), 0)
    return binascii.crc_hqx(packet[4:], head)


def is_discard(packet_id):
    """Discard packets (sent until sync and between frames) have "ID field ... always xFxx"
    (DS 4.2.2.1), i.e. 0xF in bits 11..8, not in the top nibble; the spec's wording (top nibble
    0xF) is accepted too. Neither can be a real packet number (0..62, top nibble 0 or TTT)."""
    return (packet_id & 0x0F00) == 0x0F00 or (packet_id >> 12) == 0xF


class SyncError(Exception):
    """The packet stream lost its framing (bad CRC, packet out of order): resynchronize."""


class FrameAssembler:
    """Collects the packets of one VoSPI frame: 60 image rows, plus 3 telemetry rows (A, B, C)
    before them ("header") or after them ("footer") when the camera has telemetry enabled.
    feed() returns (rows, telemetry_a, t_first_us) when a frame is complete, else None. After an
    error it skips packets until the next packet 0 (for at most 3 frames' worth of packets)."""

    def __init__(self, telemetry="off"):
        self.telemetry = telemetry
        self.n_packets = HEIGHT if telemetry == "off" else HEIGHT + 3
        self.packets = []
        self.t_first_us = 0
        self.hunting = 0  # > 0: packets skipped so far while waiting for a packet 0

    def _fail(self, why):
        self.packets, self.hunting = [], 1
        raise SyncError(why)

    def feed(self, packet, t_us):
        if len(packet) != PACKET_LEN:
            raise SyncError("short packet (%d bytes)" % len(packet))
        packet_id = (packet[0] << 8) | packet[1]
        if is_discard(packet_id):
            return None
        number = packet_id & 0x0FFF
        crc = (packet[2] << 8) | packet[3]
        if vospi_crc(packet) != crc:
            self._fail("CRC mismatch in packet %d" % number)
        if self.hunting:
            if number != 0:
                self.hunting += 1
                if self.hunting > 3 * self.n_packets:
                    self._fail("no frame start in %d packets" % (3 * self.n_packets))
                return None
            self.hunting = 0
        if number == 20 and packet_id >> 12 != 0:
            log.warning("segment bits set in packet 20: a Lepton 3.x (160x120, segmented) is not "
                        "supported by this forwarder")
        if number != len(self.packets):
            expected, self.packets = len(self.packets), []
            if number == 0:  # a new frame started early: begin again with it
                return self.feed(packet, t_us)
            hint = " (telemetry enabled on the camera? use --telemetry)" if number >= HEIGHT else ""
            self._fail("packet %d, expected %d%s" % (number, expected, hint))
        if number == 0:
            self.t_first_us = t_us
        self.packets.append(packet[4:])
        if len(self.packets) < self.n_packets:
            return None
        rows, self.packets = self.packets, []
        if self.telemetry == "header":
            return rows[3:], rows[0], self.t_first_us
        if self.telemetry == "footer":
            return rows[:HEIGHT], rows[HEIGHT], self.t_first_us
        return rows, None, self.t_first_us


# ---- telemetry row A (DS "Telemetry Modes", table "Telemetry Row A Format") ----------------------
# 80 big-endian u16 words; 32-bit values are two words, least significant word first.
# Word 1-2 time counter (ms since boot), 3-4 status bits (bits 5..4: FFC state 0 never
# commanded, 1 imminent, 2 in progress, 3 complete), 20-21 frame counter, 24 FPA temperature
# in kelvin x 100, 30-31 time counter at the last FFC. The frame counter "only increments on new
# frames" (DS 4.2.3.3), so equal counters mark the repeated frames of the 27 Hz VoSPI stream.
def parse_telemetry_a(row):
    w = struct.unpack(">80H", row)
    u32 = lambda i: w[i] | (w[i + 1] << 16)
    return {"valid": u32(1) != 0,  # a zero uptime marks a corrupt row (as public drivers do)
            "ffc_state": (u32(3) >> 4) & 0x3, "frame_counter": u32(20),
            "fpa_temp_ck": w[24], "last_ffc_ms": u32(30)}


def rows_to_pixels(rows, deci_kelvin=False):
    """Big-endian sensor rows -> little-endian u16 pixel bytes in centikelvin."""
    px = array.array("H", b"".join(rows))
    if sys.byteorder == "little":
        px.byteswap()  # now native values
    if deci_kelvin:  # TLinear resolution 0.1 K: scale to 0.01 K
        px = array.array("H", (min(v * 10, 0xFFFF) for v in px))
    if sys.byteorder == "big":
        px.byteswap()
    return px.tobytes()


class Frame:
    """One new sensor frame, ready to send: pixels are little-endian u16 bytes."""
    __slots__ = ("frame_id", "t_us", "flags", "fpa_temp_ck", "pixels")

    def __init__(self, frame_id, t_us, flags, fpa_temp_ck, pixels):
        self.frame_id, self.t_us, self.flags = frame_id, t_us, flags
        self.fpa_temp_ck, self.pixels = fpa_temp_ck, pixels


class FrameTracker:
    """Turns complete VoSPI frames into new sensor frames: drops repeats (same telemetry frame
    counter or, without telemetry, the same pixels), numbers frames and sets the flags."""

    def __init__(self, deci_kelvin=False):
        self.deci_kelvin = deci_kelvin
        self.frame_id = 0
        self.prev_tel = None
        self.prev_pixels = None

    def update(self, rows, tel_row, t_us):
        tel = parse_telemetry_a(tel_row) if tel_row is not None else None
        if tel is not None and not tel["valid"]:
            tel = None
        pixels = rows_to_pixels(rows, self.deci_kelvin)
        if tel is not None and self.prev_tel is not None:
            if tel["frame_counter"] == self.prev_tel["frame_counter"]:
                return None
        elif pixels == self.prev_pixels:
            return None
        flags, fpa = 0, 0
        if tel is not None:
            state, prev = tel["ffc_state"], self.prev_tel
            flags = TELEMETRY_VALID | (FFC_IMMINENT if state == 1 else 0) | \
                (FFC_IN_PROGRESS if state == 2 else 0)
            if prev is not None and state == 3 and \
                    (prev["ffc_state"] != 3 or tel["last_ffc_ms"] != prev["last_ffc_ms"]):
                flags |= FFC_FINISHED
            fpa = tel["fpa_temp_ck"]
        self.prev_tel, self.prev_pixels = tel, pixels
        self.frame_id += 1
        return Frame(self.frame_id, t_us, flags, fpa, pixels)


# ---- newest-frame server ----------------------------------------------------------------------
class LatestFrame:
    """One slot holding the newest frame; clients wait on it. Publishing overwrites: no queue."""

    def __init__(self):
        self.cond = threading.Condition()
        self.frame = None
        self.ffc_done_id = 0  # id of the newest frame that carried FFC_FINISHED

    def publish(self, frame):
        with self.cond:
            self.frame = frame
            if frame.flags & FFC_FINISHED:
                self.ffc_done_id = frame.frame_id
            self.cond.notify_all()

    def wait_newer(self, last_id, timeout):
        with self.cond:
            self.cond.wait_for(lambda: self.frame is not None and self.frame.frame_id != last_id,
                               timeout)
            return self.frame, self.ffc_done_id


def serve_client(conn, addr, slot, stop):
    log.info("client %s:%d connected", *addr[:2])
    last_id = None
    try:
        while not stop.is_set():
            frame, ffc_done_id = slot.wait_newer(last_id, 0.5)
            if frame is None or frame.frame_id == last_id:
                continue
            flags = frame.flags
            if last_id is not None and last_id < ffc_done_id <= frame.frame_id:
                flags |= FFC_FINISHED  # the FFC ended in a frame this client skipped
            n = len(frame.pixels) // 2
            header = encode_header(WIDTH, n // WIDTH, frame.frame_id, frame.t_us, flags, frame.fpa_temp_ck)
            conn.sendall(header + frame.pixels)  # blocks while the client is slow; newer frames
            last_id = frame.frame_id             # overwrite the slot meanwhile
    except OSError as e:
        log.info("client %s:%d gone: %s", addr[0], addr[1], e)
    finally:
        conn.close()


def start_server(slot, bind, port, stop):
    """Listens on (bind, port); returns the socket (port 0 picks a free one, see getsockname)."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind((bind, port))
    srv.listen(8)

    def accept_loop():
        while not stop.is_set():
            try:
                conn, addr = srv.accept()
            except OSError:
                return  # socket closed
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # A small kernel send buffer (one message; Linux doubles it), so that the kernel does
            # not become the queue that newest-frame semantics avoid.
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, HEADER.size + 2 * WIDTH * HEIGHT)
            threading.Thread(target=serve_client, args=(conn, addr, slot, stop), daemon=True).start()

    threading.Thread(target=accept_loop, daemon=True).start()
    log.info("serving the camera stream on %s:%d", *srv.getsockname()[:2])
    return srv


# ---- frame sources ----------------------------------------------------------------------------
def now_us():
    return time.monotonic_ns() // 1000


def run_lepton(args, slot, stop):
    import spidev  # only on the Pi
    spi = spidev.SpiDev()
    spi.open(args.spi_bus, args.spi_device)
    spi.mode = 0b11  # VoSPI: CPOL = 1, CPHA = 1
    spi.max_speed_hz = args.spi_hz  # datasheet: 2.2 .. 20 MHz for Lepton 2.x
    assembler, tracker = FrameAssembler(args.telemetry), FrameTracker(args.tlinear_deci_kelvin)
    time.sleep(RESYNC_S)  # establish sync: /CS idle > 185 ms (DS 4.2.3.3.1)
    last_data_s = time.monotonic()
    while not stop.is_set():
        packet = bytes(spi.readbytes(PACKET_LEN))
        try:
            if not is_discard((packet[0] << 8) | packet[1]):
                last_data_s = time.monotonic()
            elif time.monotonic() - last_data_s > 1.0:  # ~27 VoSPI frame times of discards only
                raise SyncError("no data packets for 1 s")
            got = assembler.feed(packet, now_us())
        except SyncError as e:
            log.warning("VoSPI resync: %s", e)
            time.sleep(RESYNC_S)
            last_data_s = time.monotonic()
            continue
        if got is not None:
            frame = tracker.update(*got)
            if frame is not None:
                slot.publish(frame)
    spi.close()


def fake_frame(frame_id, t_s, ffc_period_s=180.0):
    """A synthetic frame: a 20..33 deg C diagonal gradient that breathes with a 10 s period, and
    an FFC cycle every ffc_period_s (imminent 2 s, in progress 0.5 s, then finished)."""
    base = 29315 + int(round(100 * math.sin(2 * math.pi * t_s / 10.0)))
    px = array.array("H", (base + 10 * c + 10 * r for r in range(HEIGHT) for c in range(WIDTH)))
    if sys.byteorder == "big":
        px.byteswap()
    phase = t_s % ffc_period_s
    flags = TELEMETRY_VALID
    if phase >= ffc_period_s - 2.5:
        flags |= FFC_IMMINENT if phase < ffc_period_s - 0.5 else FFC_IN_PROGRESS
    return Frame(frame_id, int(t_s * 1e6), flags, 30000, px.tobytes())


def run_fake(args, slot, stop):
    t0, frame_id, prev_flags = time.monotonic(), 0, 0
    while not stop.wait(1.0 / args.fps):
        frame_id += 1
        frame = fake_frame(frame_id, time.monotonic() - t0 + 1.0)
        frame.t_us = now_us()
        if prev_flags & FFC_IN_PROGRESS and not frame.flags & FFC_IN_PROGRESS:
            frame.flags |= FFC_FINISHED
        prev_flags = frame.flags
        slot.publish(frame)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bind", default="0.0.0.0")
    p.add_argument("--port", type=int, default=DEFAULT_PORT)
    p.add_argument("--spi-bus", type=int, default=0)
    p.add_argument("--spi-device", type=int, default=0)
    p.add_argument("--spi-hz", type=int, default=16_000_000)
    p.add_argument("--telemetry", choices=("off", "header", "footer"), default="off",
                   help="where the camera puts its 3 telemetry rows (as configured over CCI)")
    p.add_argument("--tlinear-deci-kelvin", action="store_true",
                   help="camera's TLinear resolution is 0.1 K: multiply pixels by 10")
    p.add_argument("--fake", action="store_true", help="serve a synthetic gradient, no camera")
    p.add_argument("--fps", type=float, default=8.7, help="frame rate of --fake")
    p.add_argument("--self-test", action="store_true", help="run test_forwarder.py and exit")
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args(argv)
    if args.self_test:
        import os
        import unittest
        here = os.path.dirname(os.path.abspath(__file__))
        suite = unittest.defaultTestLoader.discover(here, pattern="test_forwarder.py")
        return 0 if unittest.TextTestRunner(verbosity=2).run(suite).wasSuccessful() else 1
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(message)s")
    slot, stop = LatestFrame(), threading.Event()
    srv = start_server(slot, args.bind, args.port, stop)
    try:
        (run_fake if args.fake else run_lepton)(args, slot, stop)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        srv.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
