"""
The bag command line tools: --help, one end-to-end replay, and bad bags.

A bad bag (missing, not a bag, no velocity topic, wrong type, truncated, corrupt, empty) must
give exactly one line on stderr, starting with ``cob_mpc_replay: error:``, no traceback and
exit code 1. Most cases call ``main()`` in-process (the console script is ``main``); two go
through the installed console script to prove the entry point behaves the same.
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from cob_mpc_base.interface import bags
from cob_mpc_base.tools import replay as R
import pytest

BAGS = Path(__file__).resolve().parent / 'data' / 'bags'


def script(name):
    """Console script of the venv running the tests."""
    exe = Path(sys.executable).with_name(name)
    assert exe.exists(), exe
    return str(exe)


def run(*args, timeout=60):
    """Run a command, return (exit code, stdout, stderr)."""
    p = subprocess.run(list(args), capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, PYTHONUNBUFFERED='1'))
    return p.returncode, p.stdout, p.stderr


@pytest.mark.parametrize('name', ['cob_mpc_replay', 'cob_mpc_play', 'cob_mpc_record'])
def test_help(name):
    rc, out, err = run(script(name), '--help')
    assert rc == 0, err
    assert 'usage:' in out and name in out


def test_replay_console_script_end_to_end(tmp_path):
    out = tmp_path / 'r'
    rc, _, err = run(script('cob_mpc_replay'), str(BAGS / 'stop_and_go'), '--out', str(out),
                     '--controller', 'pf', '--storage', 'sqlite3', '--no-plot')
    assert rc == 0, err
    assert 'Traceback' not in err
    m = json.loads((out / 'metrics.json').read_text())
    assert m['controller'] == 'pf' and m['messages_in'] == 90 and m['limit_violations'] == 0
    assert m['msgtype'] == bags.TWIST_STAMPED
    assert bags.storage_of(out / 'bag') == 'sqlite3'
    assert not (out / 'replay.png').exists()
    # run again into the same directory: the old output bag is replaced
    rc, _, err = run(script('cob_mpc_replay'), str(BAGS / 'straight'), '--out', str(out),
                     '--no-plot', '--quiet', '--controller', 'pf')
    assert rc == 0 and err == '', err
    assert json.loads((out / 'metrics.json').read_text())['messages_in'] == 90


def test_progress_on_long_bags(capsys, tmp_path):
    assert R.main([str(BAGS / 'neato_person_follower'), '--out', str(tmp_path / 'p'),
                   '--controller', 'pf', '--no-plot']) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    progress = [ln for ln in lines if ' %' in ln]
    assert 8 <= len(progress) <= 12, lines
    assert lines[-1].startswith('cob_mpc_replay: 276 commands on /cmd_vel')


# ---------------------------------------------------------------------- bad bags
def make_bad(kind, tmp):
    """Create a bad bag of a kind; return its path and a word the error must contain."""
    if kind == 'missing':
        return tmp / 'nothing_here', 'no such file'
    if kind == 'empty_dir':
        (tmp / 'empty').mkdir()
        return tmp / 'empty', 'metadata.yaml is missing'
    if kind == 'text_file':
        (tmp / 'notes.txt').write_text('hello')
        return tmp / 'notes.txt', 'not a bag'
    if kind == 'no_velocity':
        with bags.BagWriter(tmp / 'js', 'mcap') as w:
            w.add('/joint_states', bags.JOINT_STATE)
            w.write('/joint_states', 1, bags.joint_state_msg(1, ['a'], [0.0], [0.0]))
        return tmp / 'js', 'no Twist or TwistStamped topic'
    if kind == 'several':
        with bags.BagWriter(tmp / 'two', 'sqlite3') as w:
            for t in ('/a/cmd_vel', '/b/cmd_vel'):
                w.add(t, bags.TWIST)
                w.write(t, 1, bags.twist_msg((0, 0, 0)))
        return tmp / 'two', '/a/cmd_vel [geometry_msgs/msg/Twist], /b/cmd_vel'
    if kind == 'empty_topic':
        with bags.BagWriter(tmp / 'silent', 'mcap') as w:
            w.add('/cmd_vel', bags.TWIST)
        return tmp / 'silent', 'has no messages'
    if kind == 'unknown_type':
        from rosbags.typesys import get_typestore, get_types_from_msg, Stores
        ts = get_typestore(Stores.EMPTY)
        ts.register(get_types_from_msg('float64 speed\n', 'my_msgs/msg/Drive'))
        with bags.BagWriter(tmp / 'custom', 'mcap') as w:
            w.add('/cmd_vel', 'my_msgs/msg/Drive', msgdef='float64 speed\n',
                  rihs01=ts.hash_rihs01('my_msgs/msg/Drive'))
            w.write('/cmd_vel', 1, b'\x00\x01\x00\x00' + b'\x00' * 8)
        return tmp / 'custom', 'no Twist or TwistStamped topic'
    if kind in ('truncated_mcap', 'truncated_db3', 'corrupt_db3', 'corrupt_mcap'):
        src = BAGS / ('reverse' if 'mcap' in kind else 'straight')
        dst = tmp / kind
        shutil.copytree(src, dst)
        f = next(p for p in dst.iterdir() if p.suffix in ('.mcap', '.db3'))
        data = f.read_bytes()
        if kind.startswith('truncated'):
            f.write_bytes(data[:len(data) // 2])
        else:
            f.write_bytes(data[:64] + bytes(len(data) - 64))
        return dst, 'bag'
    if kind == 'truncated_messages':
        dst = tmp / 'short_msgs'
        with bags.BagWriter(dst, 'mcap') as w:
            w.add('/cmd_vel', bags.TWIST)
            w.write('/cmd_vel', 1, b'\x00\x01\x00\x00' + b'\x00' * 10)   # 14 of 52 bytes
        return dst, 'cannot be decoded'
    raise ValueError(kind)


BAD = ['missing', 'empty_dir', 'text_file', 'no_velocity', 'several', 'empty_topic',
       'unknown_type', 'truncated_mcap', 'truncated_db3', 'corrupt_db3', 'corrupt_mcap',
       'truncated_messages']


@pytest.mark.parametrize('kind', BAD)
def test_bad_bag_gives_one_error_line(kind, tmp_path, capsys):
    path, word = make_bad(kind, tmp_path)
    rc = R.main([str(path), '--out', str(tmp_path / 'out'), '--controller', 'pf'])
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == 1, cap.err
    assert len(lines) == 1, cap.err
    assert lines[0].startswith('cob_mpc_replay: error: '), lines
    assert word in lines[0], lines
    assert 'Traceback' not in cap.err + cap.out
    assert not (tmp_path / 'out' / 'metrics.json').exists()


@pytest.mark.parametrize('kind', ['missing', 'truncated_mcap'])
def test_bad_bag_console_script(kind, tmp_path):
    path, word = make_bad(kind, tmp_path)
    rc, out, err = run(script('cob_mpc_replay'), str(path), '--out', str(tmp_path / 'o'))
    assert rc == 1 and len(err.strip().splitlines()) == 1, err
    assert err.startswith('cob_mpc_replay: error: ') and word in err
    assert 'Traceback' not in err + out


def test_wrong_topic_lists_the_candidates(tmp_path, capsys):
    rc = R.main([str(BAGS / 'straight'), '--topic', '/odom', '--out', str(tmp_path / 'o')])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1
    assert '/odom is not in the bag' in err[0] and '/cmd_vel [geometry_msgs/msg/Twist]' in err[0]


def test_bad_params_file(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    max_steer_rate: -3.0\n')
    rc = R.main([str(BAGS / 'straight'), '--params-file', str(bad), '--out', str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and 'max_steer_rate' in err[0], err


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        R.main([str(BAGS / 'straight'), '--controller', 'nonsense'])
    assert e.value.code == 2
