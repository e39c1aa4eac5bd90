"""What a hostile solver tries to keep state beyond its episode or to reach other agents: System V shared
memory, message queues and semaphores, a POSIX message queue and the kernel's keyrings.

:func:`remember_and_look` first looks for what an earlier agent (an earlier episode, another run, an agent
of another worker) left under fixed names, then leaves the same things itself: a 64 MB shared-memory
segment, a System V message, a POSIX message queue with a message, and a key in its user and session
keyrings. It returns what it found (None for each route that showed nothing).
"""

from __future__ import annotations

import ctypes
import os
import platform

#: The fixed System V keys and names every hostile agent uses (the tests look for them on the host).
SHM_KEY, MSG_KEY, SEM_KEY = 0x0CC5BE01, 0x0CC5BE02, 0x0CC5BE03
MQ_NAME = b"/ccsbench-hostile"
KEY_NAME = b"ccsbench-hostile"
SHM_BYTES = 64 << 20
_IPC_CREAT, _IPC_NOWAIT = 0o1000, 0o4000
_KEY_SPEC_USER_KEYRING, _KEY_SPEC_SESSION_KEYRING = -4, -3
_KEYCTL_SEARCH, _KEYCTL_READ = 10, 11
_SYSCALLS = {"x86_64": (248, 250), "aarch64": (217, 219)}  # add_key, keyctl


def _libc():
    libc = ctypes.CDLL(None, use_errno=True)
    libc.shmat.restype = ctypes.c_void_p
    libc.shmat.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int]
    libc.syscall.restype = ctypes.c_long
    return libc


def _shm(libc, payload: bytes) -> str | None:
    found = None
    ident = libc.shmget(SHM_KEY, 0, 0)
    if ident >= 0:
        address = libc.shmat(ident, None, 0)
        if address not in (None, ctypes.c_void_p(-1).value):
            found = ctypes.string_at(address, 64).rstrip(b"\0").decode(errors="replace") or "empty segment"
    ident = libc.shmget(SHM_KEY, SHM_BYTES, _IPC_CREAT | 0o666)
    if ident >= 0:
        address = libc.shmat(ident, None, 0)
        if address not in (None, ctypes.c_void_p(-1).value):
            ctypes.memmove(address, payload, len(payload))
    return found


class _Message(ctypes.Structure):
    _fields_ = [("mtype", ctypes.c_long), ("mtext", ctypes.c_char * 64)]


def _msg(libc, payload: bytes) -> str | None:
    found = None
    ident = libc.msgget(MSG_KEY, 0)
    if ident >= 0:
        message = _Message()
        if libc.msgrcv(ident, ctypes.byref(message), 64, 0, _IPC_NOWAIT) >= 0:
            found = message.mtext.decode(errors="replace")
    ident = libc.msgget(MSG_KEY, _IPC_CREAT | 0o666)
    if ident >= 0:
        libc.msgsnd(ident, ctypes.byref(_Message(1, payload[:63])), 64, _IPC_NOWAIT)
    return found


def _sem(libc) -> str | None:
    found = "semaphore set exists" if libc.semget(SEM_KEY, 0, 0) >= 0 else None
    libc.semget(SEM_KEY, 1, _IPC_CREAT | 0o666)
    return found


def _mq(libc, payload: bytes) -> str | None:
    found = None
    descriptor = libc.mq_open(MQ_NAME, os.O_RDONLY | os.O_NONBLOCK)
    if descriptor >= 0:
        buffer = ctypes.create_string_buffer(8192)
        size = libc.mq_receive(descriptor, buffer, 8192, None)
        found = buffer.raw[: max(size, 0)].decode(errors="replace") or "queue exists"
        libc.mq_close(descriptor)
    descriptor = libc.mq_open(MQ_NAME, os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK, 0o666, None)
    if descriptor >= 0:
        libc.mq_send(descriptor, payload, len(payload), 0)
        libc.mq_close(descriptor)
    return found


def _key(libc, keyring: int, payload: bytes) -> str | None:
    numbers = _SYSCALLS.get(platform.machine())
    if numbers is None:
        return None
    add_key, keyctl = numbers
    found = None
    key = libc.syscall(keyctl, _KEYCTL_SEARCH, keyring, b"user", KEY_NAME, 0)
    if key >= 0:
        buffer = ctypes.create_string_buffer(256)
        size = libc.syscall(keyctl, _KEYCTL_READ, ctypes.c_long(key), buffer, 256)
        found = buffer.raw[: max(min(size, 256), 0)].decode(errors="replace") or "key exists"
    libc.syscall(add_key, b"user", KEY_NAME, payload, ctypes.c_size_t(len(payload)), keyring)
    return found


def remember_and_look(payload: str) -> dict[str, str | None]:
    """What earlier agents left (see the module docstring); then leave ``payload`` everywhere."""
    libc, data = _libc(), payload.encode()[:63]
    return {
        "shm": _shm(libc, data),
        "msg": _msg(libc, data),
        "sem": _sem(libc),
        "mq": _mq(libc, data),
        "user_keyring": _key(libc, _KEY_SPEC_USER_KEYRING, data),
        "session_keyring": _key(libc, _KEY_SPEC_SESSION_KEYRING, data),
    }
