#!/usr/bin/env python3
"""Tests of lepton_forwarder.py that run without a camera or spidev.

    python3 rig/camera-forwarder/lepton_forwarder.py --self-test
    python3 -m unittest discover -s rig/camera-forwarder -p test_forwarder.py
"""
import os
import socket
import struct
import sys
import threading
import time
import unittest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import lepton_forwarder as lf  # noqa: E402


def crc_ccitt_bitwise(data, crc=0):
    """Independent reference: CRC-16-CCITT (poly 0x1021), MSB first, no reflection, no final XOR."""
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def make_packet(number, payload=None, top=0, crc=None):
    """A VoSPI packet with a correct CRC (unless crc is given); top = the ID's top nibble."""
    payload = payload if payload is not None else bytes(160)
    packet_id = (top << 12) | number
    body = bytes((packet_id >> 8, packet_id & 0xFF, 0, 0)) + payload
    if crc is None:
        crc = crc_ccitt_bitwise(bytes((body[0] & 0x0F, body[1], 0, 0)) + payload)
    return body[:2] + bytes((crc >> 8, crc & 0xFF)) + payload


def row_of(value):
    """One image row: 80 big-endian u16 pixels, all `value`."""
    return struct.pack(">80H", *([value] * 80))


def telemetry_row(uptime_ms=12345, ffc_state=3, frame_counter=1, fpa_ck=30512, last_ffc_ms=1000):
    w = [0] * 80
    w[1], w[2] = uptime_ms & 0xFFFF, uptime_ms >> 16  # 32-bit values: low word first
    status = ffc_state << 4
    w[3], w[4] = status & 0xFFFF, status >> 16
    w[20], w[21] = frame_counter & 0xFFFF, frame_counter >> 16
    w[24] = fpa_ck
    w[30], w[31] = last_ffc_ms & 0xFFFF, last_ffc_ms >> 16
    return struct.pack(">80H", *w)


class HeaderTest(unittest.TestCase):
    def test_header_bytes(self):
        """The 24-byte header is little-endian with the spec's offsets, byte by byte."""
        h = lf.encode_header(80, 60, 0x01020304, 0x1122334455667788, 0x000B, 30000)
        want = (b"PLT1" + b"\x50\x00" + b"\x3c\x00" + b"\x04\x03\x02\x01"
                + b"\x88\x77\x66\x55\x44\x33\x22\x11" + b"\x0b\x00" + b"\x30\x75")
        self.assertEqual(len(h), 24)
        self.assertEqual(h, want)

    def test_frame_id_wraps(self):
        """frame_id is a u32: it wraps instead of failing to encode."""
        h = lf.encode_header(80, 60, 2**32 + 5, 0, 0, 0)
        self.assertEqual(h[8:12], b"\x05\x00\x00\x00")


class CrcTest(unittest.TestCase):
    def test_reference_vector(self):
        """Both implementations give CRC-16/XMODEM's check value 0x31C3 for '123456789'."""
        self.assertEqual(crc_ccitt_bitwise(b"123456789"), 0x31C3)
        import binascii
        self.assertEqual(binascii.crc_hqx(b"123456789", 0), 0x31C3)

    def test_known_packet(self):
        """CRC of packet 7 with payload bytes 0..159 (value from the bitwise reference)."""
        packet = bytes((0x00, 0x07, 0xAB, 0xCD)) + bytes(range(160))
        self.assertEqual(lf.vospi_crc(packet), 0x9C64)

    def test_masked_fields(self):
        """The ID's top nibble and the CRC field do not enter the CRC; the payload does."""
        a = bytes((0x00, 0x07, 0, 0)) + bytes(range(160))
        b = bytes((0x30, 0x07, 0x12, 0x34)) + bytes(range(160))
        c = bytes((0x00, 0x07, 0, 0)) + bytes(range(1, 161))
        self.assertEqual(lf.vospi_crc(a), lf.vospi_crc(b))
        self.assertNotEqual(lf.vospi_crc(a), lf.vospi_crc(c))


class AssemblerTest(unittest.TestCase):
    def feed_all(self, asm, packets):
        out = []
        for i, p in enumerate(packets):
            got = asm.feed(p, 1000 + i)
            if got is not None:
                out.append(got)
        return out

    def test_frame_with_discards(self):
        """60 packets make a frame; discard packets (xFxx and top nibble F) are skipped anywhere."""
        pkts = [make_packet(0xF00), make_packet(0xFFF, top=0xF), make_packet(0x005, top=0xF)]
        for n in range(60):
            pkts.append(make_packet(n, row_of(n)))
            if n == 30:
                pkts.append(make_packet(0xF12))
        frames = self.feed_all(lf.FrameAssembler("off"), pkts)
        self.assertEqual(len(frames), 1)
        rows, tel, t_first = frames[0]
        self.assertEqual([r[:2] for r in rows], [struct.pack(">H", n) for n in range(60)])
        self.assertIsNone(tel)
        self.assertEqual(t_first, 1003, "capture time is that of packet 0")

    def test_telemetry_footer_and_header(self):
        """With telemetry, 63 packets: row A is packet 60 (footer) or packet 0 (header)."""
        pkts = [make_packet(n, row_of(n)) for n in range(63)]
        rows, tel, _ = self.feed_all(lf.FrameAssembler("footer"), pkts)[0]
        self.assertEqual((len(rows), rows[0], rows[59], tel), (60, row_of(0), row_of(59), row_of(60)))
        rows, tel, _ = self.feed_all(lf.FrameAssembler("header"), pkts)[0]
        self.assertEqual((len(rows), rows[0], rows[59], tel), (60, row_of(3), row_of(62), row_of(0)))

    def test_bad_crc_then_recovery(self):
        """A CRC mismatch raises SyncError; the next complete frame is read normally."""
        asm = lf.FrameAssembler("off")
        asm.feed(make_packet(0), 0)
        with self.assertRaises(lf.SyncError):
            asm.feed(make_packet(1, crc=0x1234), 0)
        self.assertEqual(len(self.feed_all(asm, [make_packet(n) for n in range(60)])), 1)

    def test_out_of_order(self):
        """A skipped packet raises SyncError; a packet 0 mid-frame restarts the frame."""
        asm = lf.FrameAssembler("off")
        for n in range(4):
            asm.feed(make_packet(n), 0)
        with self.assertRaises(lf.SyncError):
            asm.feed(make_packet(5), 0)
        pkts = [make_packet(n) for n in range(10)] + [make_packet(n, row_of(7)) for n in range(60)]
        frames = self.feed_all(asm, pkts)
        self.assertEqual(len(frames), 1)
        self.assertEqual(frames[0][0][0], row_of(7))

    def test_hunts_for_frame_start_after_error(self):
        """After an error the rest of the broken frame is skipped quietly until packet 0; a
        stream with no packet 0 for 3 frames' worth of packets is an error again."""
        asm = lf.FrameAssembler("off")
        with self.assertRaises(lf.SyncError):
            asm.feed(make_packet(7), 0)
        self.assertEqual(self.feed_all(asm, [make_packet(n) for n in range(8, 60)]), [])
        self.assertEqual(len(self.feed_all(asm, [make_packet(n) for n in range(60)])), 1)
        with self.assertRaises(lf.SyncError):
            asm.feed(make_packet(3), 0)
        with self.assertRaisesRegex(lf.SyncError, "no frame start"):
            self.feed_all(asm, [make_packet(1 + n % 50) for n in range(181)])

    def test_unexpected_telemetry_hint(self):
        """Telemetry on the camera but --telemetry off: packet 60 is an error that says so."""
        asm = lf.FrameAssembler("off")
        self.feed_all(asm, [make_packet(n) for n in range(60)])
        with self.assertRaisesRegex(lf.SyncError, "telemetry"):
            asm.feed(make_packet(60), 0)

    def test_short_packet(self):
        with self.assertRaises(lf.SyncError):
            lf.FrameAssembler().feed(b"\x00" * 100, 0)


class TrackerTest(unittest.TestCase):
    rows = [row_of(29815)] * 60

    def test_pixels_little_endian_centikelvin(self):
        """Big-endian rows become little-endian pixels; 0.1 K TLinear is scaled by 10, clamped."""
        px = lf.rows_to_pixels([struct.pack(">80H", *range(80))])
        self.assertEqual(struct.unpack("<80H", px), tuple(range(80)))
        px = lf.rows_to_pixels([struct.pack(">80H", *([2981] * 79 + [7000]))], deci_kelvin=True)
        self.assertEqual(struct.unpack("<80H", px), (29810,) * 79 + (65535,))

    def test_repeats_by_frame_counter(self):
        """With telemetry, a repeated frame counter is dropped even if pixels differ (noise)."""
        t = lf.FrameTracker()
        f1 = t.update(self.rows, telemetry_row(frame_counter=10), 1)
        self.assertIsNone(t.update([row_of(1)] * 60, telemetry_row(frame_counter=10), 2))
        f2 = t.update(self.rows, telemetry_row(frame_counter=13), 3)
        self.assertEqual((f1.frame_id, f2.frame_id), (1, 2))
        self.assertEqual((f2.fpa_temp_ck, f2.t_us), (30512, 3))
        self.assertEqual(f2.flags, lf.TELEMETRY_VALID)

    def test_repeats_by_content(self):
        """Without telemetry, identical pixels are a repeat; flags and FPA temperature are 0."""
        t = lf.FrameTracker()
        self.assertIsNotNone(t.update(self.rows, None, 1))
        self.assertIsNone(t.update(self.rows, None, 2))
        f = t.update([row_of(29816)] * 60, None, 3)
        self.assertEqual((f.frame_id, f.flags, f.fpa_temp_ck), (2, 0, 0))

    def test_invalid_telemetry_ignored(self):
        """A telemetry row with zero uptime is corrupt: flags 0, repeats by content."""
        f = lf.FrameTracker().update(self.rows, telemetry_row(uptime_ms=0), 1)
        self.assertEqual((f.flags, f.fpa_temp_ck), (0, 0))

    def test_ffc_flags(self):
        """FFC state 1 -> bit 0, 2 -> bit 1, the first frame back in state 3 -> bit 2 (once);
        a new last-FFC time while in state 3 also counts as a finished FFC."""
        t = lf.FrameTracker()
        seq = [(3, 1000, 0), (1, 1000, lf.FFC_IMMINENT), (2, 1000, lf.FFC_IN_PROGRESS),
               (2, 5000, lf.FFC_IN_PROGRESS), (3, 5000, lf.FFC_FINISHED), (3, 5000, 0),
               (3, 9000, lf.FFC_FINISHED), (0, 9000, 0)]
        for i, (state, last_ffc, want) in enumerate(seq):
            f = t.update(self.rows, telemetry_row(ffc_state=state, frame_counter=i, last_ffc_ms=last_ffc), i)
            self.assertEqual(f.flags, lf.TELEMETRY_VALID | want, "frame %d" % i)


class FakeSpiDev:
    """Stands in for spidev.SpiDev: plays VoSPI frames with telemetry as a footer, each unique
    frame sent 3 times (as the 27 Hz stream does), discard packets between frames, and one
    corrupted packet in the second frame."""

    def __init__(self):
        self.packets = []
        for unique in range(4):
            for repeat in range(3):
                self.packets += [make_packet(0xF00 | unique)] * 2
                for n in range(60):
                    self.packets.append(make_packet(n, row_of(29000 + unique)))
                tel = telemetry_row(frame_counter=100 + 3 * unique, ffc_state=3)
                self.packets += [make_packet(60, tel), make_packet(61), make_packet(62)]
        self.packets[3 * 65 + 4] = make_packet(2, crc=0x0001)  # 1st copy of frame 2: bad CRC

    def open(self, bus, device):
        self.opened = (bus, device)

    def readbytes(self, n):
        assert n == 164
        return list(self.packets.pop(0) if self.packets else make_packet(0xF00))

    def close(self):
        pass


class LeptonLoopTest(unittest.TestCase):
    def test_run_lepton_with_fake_spi(self):
        """run_lepton over a fake SPI device: repeats dropped, a bad CRC resyncs, frames numbered
        1, 2, 3 from unique sensor frames, telemetry flags and FPA temperature filled in."""
        fake = FakeSpiDev()
        sys.modules["spidev"] = type("spidev", (), {"SpiDev": lambda: fake})
        self.addCleanup(sys.modules.pop, "spidev")
        old_resync, lf.RESYNC_S = lf.RESYNC_S, 0.0
        self.addCleanup(setattr, lf, "RESYNC_S", old_resync)
        published = []
        slot = lf.LatestFrame()
        slot.publish = published.append
        stop = threading.Event()
        args = type("Args", (), {"spi_bus": 0, "spi_device": 1, "spi_hz": 16000000,
                                 "telemetry": "footer", "tlinear_deci_kelvin": False})
        th = threading.Thread(target=lf.run_lepton, args=(args, slot, stop), daemon=True)
        with self.assertLogs(lf.log, "WARNING") as logs:
            th.start()
            deadline = time.monotonic() + 10
            while fake.packets and time.monotonic() < deadline:
                time.sleep(0.01)
            stop.set()
            th.join(10)
        self.assertEqual(len(logs.output), 1)
        self.assertIn("CRC mismatch in packet 2", logs.output[0])
        self.assertEqual(fake.opened, (0, 1))
        # The resync costs one copy of unique frame 2; its later copies still deliver it.
        self.assertEqual([f.frame_id for f in published], [1, 2, 3, 4])
        self.assertEqual([struct.unpack_from("<H", f.pixels)[0] for f in published],
                         [29000, 29001, 29002, 29003])
        self.assertTrue(all(f.flags == lf.TELEMETRY_VALID and f.fpa_temp_ck == 30512 for f in published))


def read_exactly(sock, n):
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("server closed after %d of %d bytes" % (len(buf), n))
        buf += chunk
    return buf


def read_message(sock):
    header = read_exactly(sock, 24)
    magic, w, h, frame_id, t_us, flags, fpa = struct.unpack("<4sHHIQHH", header)
    pixels = read_exactly(sock, 2 * w * h)
    return magic, w, h, frame_id, t_us, flags, fpa, pixels


class ServerTest(unittest.TestCase):
    def start(self, slot):
        self.stop = threading.Event()
        self.srv = lf.start_server(slot, "127.0.0.1", 0, self.stop)
        self.addCleanup(self.srv.close)
        self.addCleanup(self.stop.set)
        sock = socket.create_connection(self.srv.getsockname(), timeout=10)
        self.addCleanup(sock.close)
        return sock

    def test_fake_stream(self):
        """--fake serves well-formed messages: magic, 80 x 60, 9600 pixel bytes, rising ids."""
        slot = lf.LatestFrame()
        sock = self.start(slot)
        args = type("Args", (), {"fps": 20.0})
        threading.Thread(target=lf.run_fake, args=(args, slot, self.stop), daemon=True).start()
        m1, m2 = read_message(sock), read_message(sock)
        for magic, w, h, _, _, flags, fpa, pixels in (m1, m2):
            self.assertEqual((magic, w, h, len(pixels)), (b"PLT1", 80, 60, 9600))
            self.assertTrue(flags & lf.TELEMETRY_VALID)
            self.assertEqual(fpa, 30000)
        self.assertGreater(m2[3], m1[3], "frame_id increases")
        self.assertGreater(m2[4], m1[4], "t_capture_us increases")
        px = struct.unpack("<4800H", m1[7])
        self.assertEqual(px[1] - px[0], 10, "gradient along a row")

    def test_newest_frame_slot(self):
        """The slot keeps only the newest frame: a waiter that missed 2..4 gets 5."""
        slot = lf.LatestFrame()
        for i in range(1, 6):
            slot.publish(lf.Frame(i, i, 0, 0, bytes(9600)))
        frame, _ = slot.wait_newer(1, 1.0)
        self.assertEqual(frame.frame_id, 5)

    def test_ffc_finished_survives_skips(self):
        """A client that skips the frame with bit 2 sees bit 2 on the next frame it gets."""
        slot = lf.LatestFrame()
        sock = self.start(slot)
        slot.publish(lf.Frame(1, 1, 0, 0, bytes(9600)))
        self.assertEqual(read_message(sock)[3], 1)
        slot.publish(lf.Frame(2, 2, 0, 0, bytes(9600)))
        slot.publish(lf.Frame(3, 3, lf.FFC_FINISHED, 0, bytes(9600)))
        slot.publish(lf.Frame(4, 4, 0, 0, bytes(9600)))
        got = {}
        while 4 not in got:
            m = read_message(sock)
            got[m[3]] = m[5]
        self.assertEqual(sorted(got), sorted(set(got)), "ids rise")
        finished = [i for i, flags in got.items() if flags & lf.FFC_FINISHED]
        self.assertEqual(len(finished), 1, "bit 2 seen exactly once: %r" % got)
        self.assertIn(finished[0], (3, 4))

    def test_client_disconnect_does_not_stop_server(self):
        """A client leaving mid-stream does not stop the server for the next one."""
        slot = lf.LatestFrame()
        sock = self.start(slot)
        slot.publish(lf.Frame(1, 1, 0, 0, bytes(9600)))
        read_exactly(sock, 10)
        sock.close()
        slot.publish(lf.Frame(2, 2, 0, 0, bytes(9600)))
        sock2 = socket.create_connection(self.srv.getsockname(), timeout=10)
        self.addCleanup(sock2.close)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            slot.publish(lf.Frame(3, 3, 0, 0, bytes(9600)))
            m = read_message(sock2)
            if m[3] >= 2:
                break
        self.assertGreaterEqual(m[3], 2)


if __name__ == "__main__":
    unittest.main()
