"""
Fuzzed MCAP files into every reader of the command line: a clear line or a recovered file.

Issue 9's file campaign. From a small valid recording (the first 400 kB of the shipped
``bags/ramp_B.mcap``, recovered into a finished file: ~3,700 messages of every topic, zstd
chunks with CRCs, a summary) :func:`cases` builds 60 damaged files, deterministically (seeded):

* empty (0 bytes), the magic alone, a wrong magic, random bytes, random bytes behind a valid
  magic;
* truncated at 14 offsets (inside the header, the first records, chunks, the summary, the
  footer, the closing magic);
* 30 bit flips (1, 8 and 64 bits at random offsets);
* huge records: the first record's length field set to 2^63 - 1 and to 2^40, a chunk's
  uncompressed size set to 2^40 (a reader that trusts it allocates a terabyte), a record length
  just past the end of the file;
* the file twice in a row (a second header where a footer should be).

Each goes through ``maglev analyze log``, ``maglev view --rrd`` and ``maglev replay --recover``
(in this process, through ``maglev_ros.cli.main``, the entry point's code, with a 60 s alarm
per call: a hang fails the test), and a third of them through ``maglev replay`` as a real
process over SHM (it plays what it can read). What each must do:

* no traceback, no exception out of ``cli.main``, no hang;
* exit 0 (it could read everything it needs), 1 (``replay``: played the readable part of a
  damaged file, said so), or 2 with a message that starts ``maglev <command>: error:`` (nothing
  usable) -- one line;
* ``view --rrd`` and ``--recover``: on exit 2 nothing under the output's name; a written
  ``.rrd`` is complete, a recovered ``.mcap`` reads back complete (an independent reader, the
  ``mcap`` package) and has at most the base file's messages.

The counts per outcome are printed (``-s``) and were, when written: see docs/faults.md.
Wall time: about 60-90 s (rerun conversion dominates).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
import random
import signal
import struct
import subprocess

from _testbed import MAGLEV
from maglev_ros import cli
from maglev_ros.io import mcap_io
from mcap.reader import make_reader
import pytest

REPO = Path(__file__).resolve().parent.parent
MAGIC = b'\x89MCAP0\r\n'
CALL_TIMEOUT = 60  # s per command: a reader that hangs fails here, not in CI's overall limit


class Hang(Exception):
    pass


@pytest.fixture(scope='module')
def base(tmp_path_factory) -> Path:
    """Return a small finished recording: the first 400 kB of the shipped ramp_B bag, recovered."""
    d = tmp_path_factory.mktemp('fuzz_base')
    head = d / 'head.mcap'
    head.write_bytes((REPO / 'bags' / 'ramp_B.mcap').read_bytes()[:400_000])
    out = d / 'base.mcap'
    report = mcap_io.recover(head, out)
    assert report.messages > 1000
    return out


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level records after the magic, until the footer."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data) - len(MAGIC):
        op, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        out.append((pos, op, length))
        if op == 0x02:  # footer
            break
        pos += 9 + length
    return out


def cases(data: bytes) -> list[tuple[str, bytes]]:
    """Damaged variants of ``data`` (a valid MCAP file), named; deterministic."""
    rng = random.Random(20261218)
    n = len(data)
    recs = _records(data)
    chunks = [r for r in recs if r[1] == 0x06]
    out = [
        ('empty', b''),
        ('magic only', MAGIC),
        ('wrong magic', b'\x89MCAX0\r\n' + data[8:]),
        ('random bytes', bytes(rng.getrandbits(8) for _ in range(4096))),
        ('magic + random bytes', MAGIC + bytes(rng.getrandbits(8) for _ in range(4096))),
        ('file twice', data + data),
    ]
    cut_points = [3, 8, 12, recs[1][0] + 5, chunks[0][0] + 20, chunks[0][0] + 2000]
    cut_points += [chunks[len(chunks) // 2][0] + 7, chunks[-1][0] + chunks[-1][2] // 2]
    cut_points += [recs[-1][0] - 100, recs[-1][0] + 3, n - 8, n - 3, n - 1]
    cut_points += [rng.randrange(16, n - 16)]
    out += [(f'truncated at {c} of {n}', data[:c]) for c in cut_points]
    for bits in (1, 8, 64):
        for _ in range(10):
            b = bytearray(data)
            for _ in range(bits):
                i = rng.randrange(len(MAGIC), n - len(MAGIC))
                b[i] ^= 1 << rng.randrange(8)
            out.append((f'{bits} bit(s) flipped', bytes(b)))

    def with_u64(off: int, value: int, what: str) -> tuple[str, bytes]:
        b = bytearray(data)
        struct.pack_into('<Q', b, off, value)
        return what, bytes(b)

    first = recs[0][0]
    c0 = chunks[0][0]
    # chunk record: start time (8), end time (8), uncompressed size (8), CRC (4), ...
    out += [
        with_u64(first + 1, 2**63 - 1, 'first record length 2^63-1'),
        with_u64(first + 1, 2**40, 'first record length 2^40'),
        with_u64(first + 1, n, 'first record length past the end of the file'),
        with_u64(c0 + 1, 2**62, 'chunk record length 2^62'),
        with_u64(c0 + 9 + 16, 2**40, 'chunk uncompressed size 2^40'),
        with_u64(recs[-1][0] + 1, 2**50, 'footer length 2^50'),
    ]
    return out


def _call(argv: list[str]) -> tuple[int, str, str]:
    """``cli.main(argv)`` in this process: exit status, stdout, stderr; Hang after the alarm."""

    def alarm(signum, frame):
        raise Hang(' '.join(argv))

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(CALL_TIMEOUT)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(argv)
            except SystemExit as exc:  # argparse
                rc = exc.code if isinstance(exc.code, int) else 2
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return rc, out.getvalue(), err.getvalue()


def _check_error_line(command: str, rc: int, err: str, name: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert 'Traceback' not in err, f'{name}: {command}: traceback\n{err}'
    if rc == 2:
        errors = [ln for ln in lines if ln.startswith(f'maglev {command}: error:')]
        assert len(errors) == 1, f'{name}: {command}: exit 2 without one error line: {lines}'


def _read_back(path: Path) -> int:
    """Messages of a finished MCAP file, read with the mcap package (summary and all)."""
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        count = sum(1 for _ in reader.iter_messages())
    assert count == summary.statistics.message_count
    return count


def test_fuzzed_files_give_a_line_or_a_recovered_file(base, tmp_path, capsys):
    data = base.read_bytes()
    base_messages = _read_back(base)
    outcomes: dict[str, dict[int, int]] = {'analyze log': {}, 'view': {}, 'recover': {}}
    for i, (name, blob) in enumerate(cases(data)):
        f = tmp_path / f'case{i}.mcap'
        f.write_bytes(blob)
        rc, _, err = _call(['analyze', 'log', str(f), '--no-plot'])
        assert rc in (0, 2), f'{name}: analyze log exit {rc}: {err}'
        _check_error_line('analyze', rc, err, name)
        outcomes['analyze log'][rc] = outcomes['analyze log'].get(rc, 0) + 1

        rrd = tmp_path / f'case{i}.rrd'
        rc, _, err = _call(['view', str(f), '--rrd', str(rrd)])
        assert rc in (0, 2), f'{name}: view exit {rc}: {err}'
        _check_error_line('view', rc, err, name)
        assert rrd.exists() == (rc == 0), f'{name}: view exit {rc}, .rrd written: {rrd.exists()}'
        assert not list(tmp_path.glob(f'.case{i}.rrd.partial')), name
        outcomes['view'][rc] = outcomes['view'].get(rc, 0) + 1

        fixed = tmp_path / f'case{i}.fixed.mcap'
        rc, _, err = _call(['replay', '--recover', str(f), '-o', str(fixed)])
        assert rc in (0, 2), f'{name}: recover exit {rc}: {err}'
        _check_error_line('replay', rc, err, name)
        if rc == 0:
            assert _read_back(fixed) <= base_messages, name
        else:
            assert not fixed.exists(), f'{name}: recover failed but left {fixed}'
        outcomes['recover'][rc] = outcomes['recover'].get(rc, 0) + 1
        for p in (rrd, fixed):
            p.unlink(missing_ok=True)
    with capsys.disabled():
        print(f'\n[fuzz] {len(cases(data))} damaged files; exit status -> count: {outcomes}')


def test_fuzzed_files_into_replay_processes(base, tmp_path, ros_env):
    """Every third damaged file played by ``maglev replay`` (a real process, SHM, no listener)."""
    data = base.read_bytes()
    seen: dict[int, int] = {}
    for i, (name, blob) in enumerate(cases(data)[::3]):
        f = tmp_path / f'case{i}.mcap'
        f.write_bytes(blob)
        try:
            proc = subprocess.run(
                [*MAGLEV, 'replay', str(f), '--rate', '0', '--quiet'],
                env=dict(ros_env, PYTHONDONTWRITEBYTECODE='1'),
                capture_output=True,
                text=True,
                timeout=CALL_TIMEOUT,
                cwd=tmp_path,
            )
        except subprocess.TimeoutExpired:
            pytest.fail(f'{name}: maglev replay hung for {CALL_TIMEOUT} s')
        assert proc.returncode in (0, 1, 2), f'{name}: exit {proc.returncode}: {proc.stderr}'
        assert 'Traceback' not in proc.stderr, f'{name}:\n{proc.stderr}'
        lines = [ln for ln in proc.stderr.splitlines() if ln.startswith('maglev replay:')]
        if proc.returncode:
            assert len(lines) >= 1 and 'error' in lines[0], f'{name}: {proc.stderr}'
        seen[proc.returncode] = seen.get(proc.returncode, 0) + 1
    print(f'[fuzz replay] exit status -> count: {seen}')
    assert sum(seen.values()) == len(cases(data)[::3])
