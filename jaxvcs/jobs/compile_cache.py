"""Compile once: JAX's persistent compilation cache for the ``jaxvcs`` commands, and
progress lines while XLA compiles.

The commands (``jaxvcs montecarlo``, ``jaxvcs tune``) call :func:`enable` before any
JAX work: every compiled program is written to a folder on disk and read back by the
next run with the same program, JAX/jaxlib version and XLA flags, so a second
identical command skips XLA's compilation. The commands' big programs (the rollout
chunks, the tuner's gradient) go through :func:`compile_traced`, which also saves the
compiled executable, so a second run skips tracing and lowering as well. The folder:

* ``$JAXVCS_COMPILE_CACHE`` if set, ``off`` (or ``0``, ``none``, empty) to switch it off;
* otherwise ``$XDG_CACHE_HOME/jaxvcs/xla``, i.e. ``~/.cache/jaxvcs/xla`` by default.

Small start-up values whose programs would otherwise be traced and lowered again in
every process only to be found in XLA's cache (a start's inverse kinematics, a passed
input check) are kept beside the programs by :func:`remembered`, keyed the same way.

Deleting the folder is always safe (the next run compiles again). The library itself
never switches the cache on: a script that wants it calls :func:`enable` too.

The cache never crashes or misleads a run (:func:`compile_traced`): a program with a
custom call (e.g. LAPACK behind ``jnp.linalg.pinv`` / ``solve`` / ``eigh``) or with a
plug-in's code is never saved by jaxvcs, only XLA's own cache (keyed by the program
lowered in this process) serves it; every saved file carries a checksum, and a damaged
one is removed and compiled again with one warning line.

:func:`report` prints "compiling legendre, chunk 1024 ..." and then the time taken,
split into tracing, lowering and XLA (or the cache read), from JAX's own monitoring
events; :func:`set_log` (the commands pass a function that writes to stderr unless
``--quiet``) turns the lines on; the library default is silent.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
import time

ENV = "JAXVCS_COMPILE_CACHE"
OFF = ("", "0", "off", "none", "false", "no")

_EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
           "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
           "/jax/core/compile/backend_compile_duration": "xla",
           "/jax/compilation_cache/cache_retrieval_time_sec": "cache_read"}
_totals = dict.fromkeys(set(_EVENTS.values()) | {"cache_hits", "cache_misses",
                                                  "executable_loads"}, 0.0)
_lock = threading.Lock()
_listening = False
_log = None


def default_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxvcs", "xla")


def cache_dir() -> str | None:
    """The cache folder this process would use (None: switched off by the env var)."""
    value = os.environ.get(ENV)
    if value is None:
        return default_dir()
    return None if value.strip().lower() in OFF else os.path.abspath(os.path.expanduser(value))


def enable(path: str | None = None) -> str | None:
    """Switch JAX's persistent compilation cache on for this process (every program,
    however fast it compiled) in ``path`` or :func:`cache_dir`; returns the folder, or
    None when switched off or the folder cannot be created (then JAX compiles as usual,
    with a one-line notice through the log)."""
    import jax
    folder = path or cache_dir()
    if folder is None:
        return None
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as e:
        _say(f"compile cache off: cannot create {folder!r} ({e.strerror}); set {ENV}")
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    _listen()
    return folder


def set_log(log) -> None:
    """log(text) receives the progress lines (None: silent)."""
    global _log
    _log = log
    _listen()


def _say(text):
    if _log is not None:
        _log(text)


def _listen():
    global _listening
    if _listening:
        return
    from jax import monitoring

    def duration(event, seconds, **_):
        key = _EVENTS.get(event)
        if key is not None:
            with _lock:
                _totals[key] += seconds

    def count(event, **_):
        if event == "/jax/compilation_cache/cache_hits":
            with _lock:
                _totals["cache_hits"] += 1
        elif event == "/jax/compilation_cache/cache_misses":
            with _lock:
                _totals["cache_misses"] += 1

    monitoring.register_event_duration_secs_listener(duration)
    monitoring.register_event_listener(count)
    _listening = True


def totals() -> dict:
    """Seconds spent so far in this process tracing, lowering, in XLA and reading the
    cache, and the cache hits / misses (needs :func:`enable` or :func:`set_log` first)."""
    with _lock:
        return dict(_totals)


@contextlib.contextmanager
def report(label: str):
    """Around a compilation: "compiling LABEL ..." then "compiled LABEL in X s (...)".

    Yields a dict filled on exit with wall_s and the per-phase seconds.
    """
    _listen()
    before = totals()
    _say(f"compiling {label} ...")
    t0 = time.perf_counter()
    info: dict = {}
    yield info
    info["wall_s"] = time.perf_counter() - t0
    after = totals()
    info.update({k: after[k] - before[k] for k in after})
    hit = info["cache_hits"] > 0 and info["cache_misses"] == 0
    if info["executable_loads"] > 0 and info["cache_misses"] == 0:
        where = "the saved executable loaded"
    elif hit:
        where = f"from the cache in {info['cache_read']:.1f} s"
    else:
        where = f"XLA {info['xla']:.1f} s"
    _say(f"compiled {label} in {info['wall_s']:.1f} s (trace {info['trace']:.1f} s, lower "
         f"{info['lower']:.1f} s, {where})")


def _source_digest() -> str:
    """A hash of the source of jaxvcs (and of the tuning package beside it, whose
    objective ``jaxvcs tune`` compiles): a saved program is never reused by other code."""
    import hashlib
    h = hashlib.sha256()
    walk = [w for r in _source_roots() if os.path.isdir(r) for w in sorted(os.walk(r))]
    for folder, dirs, files in walk:
        dirs.sort()
        for name in sorted(files):
            if name.endswith(".py"):
                with open(os.path.join(folder, name), "rb") as f:
                    h.update(name.encode())
                    h.update(f.read())
    return h.hexdigest()


_SOURCE = None


def _source_roots() -> list[str]:
    """The folders of jaxvcs and of the tuning package beside it (this file is
    jaxvcs/jobs/compile_cache.py: the package is two folders up)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return [root, os.path.join(os.path.dirname(root), "tuning")]


def _host_cpu() -> str:
    """The host CPU's model and instruction-set flags: XLA compiles CPU code for the
    machine it runs on, and a cache folder in a home shared by different machines (a
    cluster) must not hand one machine's executable to another."""
    import platform
    text = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("model name", "flags")):
                    text += "|" + line.split(":", 1)[1].strip()
                if line.startswith("flags"):
                    break
    except OSError:
        pass
    return text


# Custom-call targets that are only annotations for XLA's SPMD partitioner (gone from the
# compiled program), not kernels the executable calls.
_PARTITIONER_MARKERS = frozenset({"Sharding", "SPMDFullToShardShape", "SPMDShardToFullShape",
                                  "annotate_device_placement"})
_CUSTOM_CALL = re.compile(r'custom_call\s*@([\w$.\-]+)|call_target_name\s*=\s*"([^"]+)"'
                          r'|custom_call_target="([^"]+)"')


def custom_calls(text: str) -> set[str]:
    """The custom-call targets (kernels outside XLA, e.g. LAPACK's ``lapack_sgesdd_ffi``
    behind ``jnp.linalg.pinv``) named in a StableHLO or HLO text, less the partitioner's
    annotations."""
    return {a or b or c for a, b, c in _CUSTOM_CALL.findall(text)} - _PARTITIONER_MARKERS


# Top-level modules whose classes may appear in a saved program's arguments: their code is
# fixed by the versions in the key (JAX, jaxlib) or carries no traced code (containers).
_VERSIONED = ("builtins", "collections", "typing", "jax", "jaxlib", "numpy")


def own_code(*objects) -> bool:
    """True when every class of ``objects`` (an object's own class and, for a pytree, the
    class of each of its nodes; a class stands for itself) is jaxvcs's or the tuner's (the
    source hashed into a saved program's key) or JAX's, NumPy's or a builtin.

    A plug-in (a user's controller, gains, trajectory) is not: its source is not in the
    key, so a program saved from it could be reused after the user edits the file."""
    import jax
    roots = [os.path.realpath(r) + os.sep for r in _source_roots()]

    def classes(obj):
        if isinstance(obj, type):
            yield obj
            return
        yield type(obj)
        stack = [jax.tree_util.tree_structure(obj)]
        while stack:
            tree = stack.pop()
            data = tree.node_data()
            if data is not None:
                yield data[0]
            stack.extend(tree.children())

    for obj in objects:
        for cls in classes(obj):
            module = getattr(cls, "__module__", None) or ""
            if module.split(".")[0] in _VERSIONED:
                continue
            path = getattr(sys.modules.get(module), "__file__", None)
            if not path or not os.path.realpath(path).startswith(tuple(roots)):
                return False
    return True


def compile_traced(fn, args, key: str, label: str, code=()):
    """``jax.jit(fn).lower(*args).compile()``, with the traced program saved too.

    XLA's cache skips compilation, but tracing the scalar-form closed loop costs more
    than XLA on a warm cache (seconds), and lowering the program again costs about as
    much as reading XLA's cache. With the cache on, two things are saved in
    ``cache_dir()/programs``, both keyed by the JAX and jaxlib versions, the devices, the
    host CPU, XLA_FLAGS and x64, and each with a SHA-256 of its bytes (a damaged file is
    recompiled with one warning, never loaded):

    * the traced program (``jax.export``: StableHLO), keyed also by ``key`` and the
      jaxvcs source: a later run loads it instead of tracing;
    * the executable XLA compiled from it (``jax.experimental.serialize_executable``),
      keyed by that program without its source locations (an edit that only moves
      code keeps it): a later run loads it and runs it, with no
      lowering or XLA at all. Where it cannot be saved or loaded (a damaged file, a
      program XLA's own cache served) the run lowers the program and reads XLA's cache.

    Only a program proven safe to reload is saved (the rest is traced and lowered in
    this process every run; XLA's own cache, keyed by the lowered program itself, may
    still serve XLA's part):

    * nothing is saved for a program with code outside jaxvcs (``code``: the objects
      ``fn`` closes over, e.g. the controller; ``args``' pytree classes count too; see
      :func:`own_code`), whose source the key cannot cover;
    * nothing is saved for a program with a custom call (:func:`custom_calls`: a LAPACK
      kernel from ``jnp.linalg.pinv`` / ``solve`` / ``eigh`` ...). A deserialized
      executable calls such kernels without the set-up their lowering does in a new
      process (jaxlib fills LAPACK's function table only when it lowers or imports a
      LAPACK call): it crashed the process (segmentation fault) at its first call;
    * no executable is saved whose compiled program has a custom call.

    Anything the export cannot do (e.g. several processes) falls back to the plain
    path. Returns the compiled program.
    """
    import hashlib

    import jax
    global _SOURCE
    folder = jax.config.jax_compilation_cache_dir
    with report(label):
        if not folder or jax.process_count() > 1 or not own_code(args, *code):
            return jax.jit(fn).lower(*args).compile()
        if _SOURCE is None:
            _SOURCE = _source_digest()
        machine = _machine()
        from jax import export
        # the saved program takes and returns flat leaves: JAX serializes only its own
        # pytree types, and the tree (static fields included) is part of ``key``
        leaves, tree = jax.tree_util.tree_flatten(args)
        # and how the arguments lie on the devices: a program exported for a batch
        # sharded over 2 devices is another program than the same batch on one ("Expected
        # args to have 2 shards" when the one was loaded for the other)
        layout = ";".join(str(getattr(x, "sharding", None)) for x in leaves)
        digest = hashlib.sha256(f"{key}|{_SOURCE}|{machine}|{layout}".encode()).hexdigest()
        path = os.path.join(folder, "programs", digest[:32] + ".jaxexport")
        # The outputs are flat leaves too (a result NamedTuple such as
        # studies.metrics.Metrics is none of JAX's types: its export failed, so nothing
        # was saved); their tree is saved beside the program, so a later run need not
        # trace fn to rebuild it.
        import pickle
        box = []

        def flat_fn(*xs):
            out_leaves, out_def = jax.tree_util.tree_flatten(fn(*tree.unflatten(xs)))
            box.append(out_def)
            return out_leaves

        def flat_call(program):
            return lambda *a: box[0].unflatten(program(*jax.tree_util.tree_leaves(a)))

        entry = _read_entry(path)
        blob = exported = program_key = None
        if entry is not None:
            try:
                # (blob, output tree[, program key]): files of earlier versions have none
                blob, out_def, *rest = pickle.loads(entry)
                program_key = rest[0] if rest else None
                box.append(out_def)
            except Exception as e:   # noqa: BLE001 - intact bytes this build cannot read
                _damaged(path, type(e).__name__)
                blob = None
        if blob is None:
            try:
                exported = export.export(jax.jit(flat_fn))(*leaves)
                if not own_code(box[0].unflatten([0] * box[0].num_leaves)):
                    # an output type of a user's (its source is not in the key): not saved
                    return jax.jit(fn).lower(*args).compile()
                text = exported.mlir_module()
                if custom_calls(text):   # never saved: lowered here
                    # (which sets the kernels up), XLA's own cache
                    return flat_call(jax.jit(exported.call).lower(*leaves).compile())
                blob = bytes(exported.serialize())
                program_key = _program_digest(text)
                entry = pickle.dumps((blob, box[0], program_key))
            except Exception:   # not exportable here (e.g. no flatbuffers, a tree that
                # cannot be pickled): the plain path
                return jax.jit(fn).lower(*args).compile()
            _write_entry(path, entry)
        # (a saved program has no custom call: none is ever written, and its checksum
        # and the format in the key keep any other file out)
        # The executable is keyed by the program itself (its StableHLO without the source
        # locations, _program_digest), not by the source: a jaxvcs change that leaves the
        # program as it was keeps its executable. (Keyed by the serialized bytes, which
        # hold every op's file and line, an edit that only moved code made a new key;
        # XLA's own cache, which ignores locations, then served the program, and an
        # executable XLA did not compile in this process is never saved: every later run
        # lowered the program and read XLA's cache, ~2 s more on the Panda.) And by the
        # arguments' layout: XLA compiles the same program for a batch on one device and
        # for one sharded over two into two executables.
        exec_path = os.path.join(folder, "programs", hashlib.sha256(
            (program_key.encode() if program_key else bytes(blob)) + machine.encode()
            + layout.encode()).hexdigest()[:32] + ".xlaexec")
        program = _load_executable(exec_path)
        if program is not None:
            return flat_call(program)
        if exported is None:
            try:
                exported = export.deserialize(bytearray(blob))
            except Exception as e:   # intact bytes that this JAX cannot read: trace again
                _damaged(path, type(e).__name__)   # (the next run saves it anew)
                return jax.jit(fn).lower(*args).compile()
        before = totals()
        program = jax.jit(exported.call).lower(*leaves).compile()
        after = totals()
        # Only an executable XLA compiled in this process is saved: one that XLA's cache
        # loaded serializes without its kernels (it fails at its first call elsewhere:
        # "Function ... not found"). A program already in XLA's cache whose executable
        # was never saved keeps this lower-and-read path.
        if (after["cache_misses"] > before["cache_misses"]
                and after["cache_hits"] == before["cache_hits"]
                and not _compiled_custom_calls(program)):
            _save_executable(program, exec_path)
        return flat_call(program)


def _machine() -> str:
    """What a saved program's or result's key holds of this process beyond the code: the
    file format, the JAX and jaxlib versions, the devices, the host CPU, XLA_FLAGS (they
    change how XLA compiles, so the bits of a result) and x64."""
    import jax
    import jaxlib
    devices = ",".join(f"{d.platform}{d.id}" for d in jax.devices())
    return "|".join([_FORMAT.decode().strip(), jax.__version__, jaxlib.__version__,
                     devices, _host_cpu(), os.environ.get("XLA_FLAGS", ""),
                     str(jax.config.jax_enable_x64)])


def remembered(what: str, inputs, compute, code=()):
    """compute() (a NumPy array or None), kept across runs: a second run with the same
    inputs reads the saved value instead of tracing, compiling and running what computed
    it (e.g. a start's inverse kinematics, a passed check: their programs are otherwise
    traced and lowered again in every process only to find them in XLA's cache).

    Saved in ``cache_dir()/results`` (with :func:`enable` on only; else compute() each
    time), keyed like a saved program (:func:`compile_traced`): ``what``, the pytree
    structure and every leaf's dtype, shape and bytes of ``inputs``, the jaxvcs source and
    :func:`_machine` (JAX, the devices, XLA_FLAGS, x64: a value computed under other flags
    may differ in its last bits). Nothing is kept for inputs or ``code`` with classes
    outside jaxvcs (:func:`own_code`: a plug-in's source is not in the key) or with
    leaves that are not numbers; an exception of compute() propagates and nothing is
    kept, so only a value (or a passed check, None) is ever reused. A float array comes
    back with its dtype and bits."""
    import hashlib
    import io

    import jax
    import numpy as np
    global _SOURCE
    folder = jax.config.jax_compilation_cache_dir
    if not folder or jax.process_count() > 1 or not own_code(inputs, *code):
        return compute()
    leaves, tree = jax.tree_util.tree_flatten(inputs)
    h = hashlib.sha256(f"{what}|{tree}".encode())
    for leaf in leaves:
        try:
            a = np.asarray(leaf)
        except Exception:   # noqa: BLE001 - e.g. a typed PRNG key: not kept
            return compute()
        if a.dtype.kind not in "biufcU":
            return compute()
        h.update(f"|{a.dtype.str}{a.shape}|".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    if _SOURCE is None:
        _SOURCE = _source_digest()
    h.update(f"|{_SOURCE}|{_machine()}".encode())
    path = os.path.join(folder, "results", h.hexdigest()[:32] + ".npy")
    entry = _read_entry(path)
    if entry is not None:
        try:
            return None if entry == b"" else np.load(io.BytesIO(entry), allow_pickle=False)
        except Exception as e:   # noqa: BLE001 - intact bytes this build cannot read
            _damaged(path, type(e).__name__)
    value = compute()
    if value is None:
        _write_entry(path, b"")
    else:
        buf = io.BytesIO()
        np.save(buf, np.asarray(value), allow_pickle=False)
        _write_entry(path, buf.getvalue())
    return value


# A location in a StableHLO text: a ``#locN = loc(...)`` definition line, or an op's or an
# argument's ``loc(#locN)`` / ``loc("name")``.
_LOCATION = re.compile(r'^#loc\d*\s*=.*\n?|\s*loc\((?:#loc\d*|"[^"]*")\)', re.M)


def _program_digest(text: str) -> str:
    """SHA-256 (hex) of a StableHLO text without its locations (each op's source file,
    line and name: debug information, not the computation), so that an edit that moves
    code but leaves the program as it was keeps the key of its saved executable."""
    import hashlib
    return hashlib.sha256(_LOCATION.sub("", text).encode()).hexdigest()


def _compiled_custom_calls(program) -> bool:
    """Whether XLA's compiled program calls a custom call (True when it cannot tell)."""
    try:
        text = program.as_text()
    except Exception:
        return True
    return "custom-call" in text or bool(custom_calls(text))


# Every saved program file: this line, the SHA-256 of the rest, the rest. A file that does
# not match (damaged, cut short, another format) is never handed to XLA.
_FORMAT = b"jaxvcs-compile-cache/3\n"
_warned: set = set()


def _read_entry(path: str) -> bytes | None:
    """The payload saved at ``path`` by :func:`_write_entry` (None: absent; a damaged or
    foreign file is removed with one warning)."""
    import hashlib
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return None
    except OSError as e:
        _damaged(path, e.strerror or str(e))
        return None
    n = len(_FORMAT)
    if not data.startswith(_FORMAT) or hashlib.sha256(data[n + 32:]).digest() != data[n:n + 32]:
        _damaged(path, "checksum mismatch")
        return None
    return data[n + 32:]


def _write_entry(path: str, payload: bytes) -> None:
    """Save payload with its checksum (quietly nothing where the folder is not writable:
    the next run compiles again)."""
    import hashlib

    from jaxvcs.jobs.io import atomic_write_bytes
    with contextlib.suppress(OSError):
        atomic_write_bytes(path, _FORMAT + hashlib.sha256(payload).digest() + payload)


def _damaged(path: str, why: str) -> None:
    """Remove a saved program that cannot be used, with one warning on stderr."""
    with contextlib.suppress(OSError):
        os.unlink(path)
    if path not in _warned:
        _warned.add(path)
        print(f"jaxvcs: warning: compile cache: the saved program {path} is damaged or from "
              f"another build ({why}); it is removed and the program compiled again",
              file=sys.stderr, flush=True)


def _load_executable(path: str):
    """The compiled program saved at ``path`` (None if absent or not loadable here)."""
    payload = _read_entry(path)
    if payload is None:
        return None
    import pickle

    import jax
    from jax.experimental import serialize_executable
    try:
        blob, in_tree, out_tree, device_ids = pickle.loads(payload)
        # on the devices it was compiled for: the default (all local devices) turns a
        # one-device program into a two-device one in a process with 2 host devices
        # ("Expected args to have 2 shards", a tune after a montecarlo in one process)
        by_id = {d.id: d for d in jax.local_devices()}
        if not all(i in by_id for i in device_ids):
            return None
        program = serialize_executable.deserialize_and_load(
            blob, in_tree, out_tree, execution_devices=[by_id[i] for i in device_ids])
    except Exception as e:   # intact, but from another build: the StableHLO path instead
        _damaged(path, type(e).__name__)
        return None
    with _lock:
        _totals["executable_loads"] += 1
    return program


def _save_executable(program, path: str) -> None:
    """Save a compiled program for :func:`_load_executable` (quietly nothing where the
    backend cannot serialize it)."""
    import pickle

    from jax.experimental import serialize_executable
    with contextlib.suppress(Exception):
        devices = [d.id for d in program.runtime_executable().local_devices()]
        _write_entry(path, pickle.dumps((*serialize_executable.serialize(program), devices)))


def first_call_reported(fn, label: str, key: str | None = None, code=()):
    """fn wrapped so that its first call (which compiles a jitted fn) runs inside
    :func:`report`; later calls go straight through.

    key: a string that identifies everything fn closes over (e.g. a fingerprint of its
    parameters): then the first call goes through :func:`compile_traced` (the traced
    program saved and reused across runs) and every call runs that compiled program,
    so the arguments must keep their shapes and dtypes. code: the objects fn closes
    over whose source may lie outside jaxvcs (see :func:`compile_traced`).
    """
    state = {"first": True, "program": None}

    def wrapped(*args):
        import jax
        if state["program"] is not None:
            return state["program"](*args)
        if not state["first"]:
            return fn(*args)
        state["first"] = False
        if key is not None:
            avals = [(x.shape, str(x.dtype)) for x in jax.tree_util.tree_leaves(args)]
            state["program"] = compile_traced(fn, args, f"{key}|{avals}", label,
                                              code=code)
            return state["program"](*args)
        with report(label):
            out = jax.block_until_ready(fn(*args))
        return out
    return wrapped
