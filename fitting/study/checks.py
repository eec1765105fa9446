"""Every check of ``python -m fitting.study``'s input, run before anything is written or
Ray starts: the options, the data sets (CSV and meta.json), ``--out`` and the Ray address.

Why a module of its own: the driver (``fitting.study.run``) must refuse bad input with an
``error:`` line naming the option or file, exit 2, and leave no trace (issue 30, items 4,
11, 13, 15); keeping the checks apart from the Ray execution makes "nothing happens
before this returns" a property of one call (:func:`check_input`), and keeps both
modules readable.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from data.canonical.format import meta_path
from data.canonical.load import load_set
from data.derived.segment_context import NoContextError, require_context
from fitting.study.hr_settings import hr_settings
from fitting.study.hr_sweep import base_variant, is_hr
from fitting.study.plan import train_config
from fitting.study.profiles import StudySettings, profile_defaults, setting_differences
from pedmujoco.task.variants import VARIANTS
from pedmujoco.tools.destinations import DestinationError, check_writable
from training.settings.config import TrainConfig

FORMAT = "pedmujoco-study"
STUDY_JSON = "study.json"
#: Seeds go to numpy/scikit-optimize random states (< 2**32) as well as torch's.
SEED_LIMIT = 2**32
#: HTTP/2's client preface and an empty SETTINGS frame: a gRPC server (Ray's GCS) answers
#: with a SETTINGS frame of its own at once; anything else does not.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
ADDRESS_TIMEOUT_S = 5.0


class StudyError(ValueError):
    """Bad input; the message names the argument, file or setting."""


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _csv_path(text: str, what: str) -> Path:
    p = Path(text)
    if not p.is_file():
        raise StudyError(f"{what} {text}: no such file")
    meta = meta_path(p)
    if not meta.is_file():
        raise StudyError(f"{what} {text}: its metadata file {meta} is missing")
    try:
        load_set(p)
    except ValueError as e:
        raise StudyError(f"{what} {text}: not a valid canonical data set: {e}") from e
    return p.resolve()


def _int_list(text: str, what: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise StudyError(f"{what} {text!r}: expected comma-separated integers") from None
    if not vals or len(set(vals)) != len(vals):
        raise StudyError(f"{what} {text!r}: expected distinct integers")
    return vals


def _at_least(value: int | None, minimum: int, option: str) -> None:
    if value is not None and value < minimum:
        raise StudyError(f"{option} must be >= {minimum}, got {value}")


def settings_from_args(a: argparse.Namespace) -> StudySettings:
    """Profile, then the explicit options; every value checked, nothing written."""
    d = profile_defaults(a.profile)
    variants = tuple(v.strip() for v in a.variants.split(",") if v.strip())
    bad = [v for v in variants if base_variant(v) not in VARIANTS]
    if not variants or bad or len(set(variants)) != len(variants):
        why = "; ".join(f"{v}: unknown base variant {base_variant(v)!r}" for v in bad if is_hr(v))
        raise StudyError(f"--variants {a.variants!r}: unknown or repeated name(s) {bad or variants}"
                         f"{' (' + why + ')' if why else ''}; known: {', '.join(VARIANTS)}, each also "
                         "as NAME_hr (with the human regulariser)")
    try:
        hr = hr_settings(a, variants, a.profile)
    except ValueError as e:
        raise StudyError(str(e)) from None
    for opt, lo in (("folds", 2), ("iters", 1), ("initial", 1), ("repeats", 1), ("cpus", 1),
                    ("train_steps", 1), ("train_batch_size", 1), ("train_gradient_steps", 1),
                    ("train_context_k", 0)):
        _at_least(getattr(a, opt), lo, f"--{opt.replace('_', '-')}")
    if a.seeds is not None:
        d["seeds"] = _int_list(a.seeds, "--seeds")
        out = [s for s in d["seeds"] if not 0 <= s < SEED_LIMIT]
        if out:
            raise StudyError(f"--seeds {a.seeds!r}: every seed must be in [0, 2**32), got {out[0]}")
    if a.ray_address is not None:
        host, _, port = a.ray_address.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise StudyError(f"--ray-address {a.ray_address!r}: expected HOST:PORT of a Ray head node")
    data = _csv_path(a.data, "--data")
    for k in ("folds", "iters", "initial", "repeats"):
        if getattr(a, k) is not None:
            d[k] = getattr(a, k)
    for opt, key in (("train_steps", "steps"), ("train_batch_size", "batch_size"),
                     ("train_gradient_steps", "gradient_steps")):
        if getattr(a, opt) is not None:
            d["train"][key] = getattr(a, opt)
    for opt, key in (("train_tau", "tau"), ("train_time_preference", "time_preference"),
                     ("train_stop_success", "stop_success")):
        value = getattr(a, opt, None)
        if value is None:
            continue
        try:
            TrainConfig(**{key: value})  # its own range check, not a copy of it
        except ValueError as e:
            raise StudyError(f"--{opt.replace('_', '-')}: {e}") from e
        d["train"][key] = value
    if a.initial_belief is not None:  # only when given: a study without it keeps its settings
        d["train"]["initial_belief"] = a.initial_belief
    for opt in ("train_context_share", "train_context_obstacles"):
        if getattr(a, opt, None) is not None and not getattr(a, "train_context_k", None):
            raise StudyError(f"--{opt.replace('_', '-')}: needs --train-context-k K > 0 (a share of "
                             "episodes with context means nothing without context)")
    for opt, key in (("train_context_k", "context_k"), ("train_context_share", "context_share"),
                     ("train_context_obstacles", "context_obstacles")):
        if getattr(a, opt, None) is not None:  # only when given, as above (issue 31)
            d["train"][key] = getattr(a, opt)
    if not 1 <= d["initial"] <= d["iters"]:
        raise StudyError(f"--initial must be in [1, --iters={d['iters']}], got {d['initial']}")
    main_set = load_set(data)
    n_pairs = len(main_set.pairs)
    if not 2 <= d["folds"] <= n_pairs:
        raise StudyError(f"--folds must be in [2, {n_pairs}] (pairs in {a.data}), got {d['folds']}")
    for v in variants:  # every training run the study will start, checked as training.sac.run would
        reg = {"hr_lambda": max(hr["lambdas"]), "hr_bc": "BC"} if is_hr(v) else {}
        try:
            train_config({"variant": base_variant(v), "seed": d["seeds"][0], "data": str(data),
                          "train": d["train"], **reg})
        except (ValueError, TypeError) as e:
            raise StudyError(f"the study's training settings (--profile {a.profile}, --train-*): {e}") from e
    context_k = int(d["train"].get("context_k", 0))
    if context_k:
        _require_context(context_k, main_set, f"--data {data}")
    evals = []
    for item in a.eval_data:
        name, sep, path = item.partition("=")
        if not sep or not name.isidentifier() or name == "data":
            raise StudyError(f"--eval-data {item!r}: expected NAME=PATH with NAME a word other than 'data'")
        p = _csv_path(path, f"--eval-data {name}:")
        if context_k:
            _require_context(context_k, load_set(p), f"--eval-data {name} {p}")
        evals.append((name, str(p), sha256(p)))
    if len({e[0] for e in evals}) != len(evals):
        raise StudyError("--eval-data: repeated NAME")
    return StudySettings(data=str(data), data_sha256=sha256(data), profile=a.profile, variants=variants,
                         seeds=tuple(d["seeds"]), folds=d["folds"], iters=d["iters"], initial=d["initial"],
                         repeats=d["repeats"], eval_repeats=d["eval_repeats"],
                         bc_ped_epochs=d["bc_ped_epochs"], bc_veh_epochs=d["bc_veh_epochs"],
                         train=d["train"], eval_data=tuple(evals), hr=hr)


def inputs(st: StudySettings) -> dict[str, dict[str, str]]:
    """The study's data files whose hash is not among its settings: each data set's
    meta.json (site geometry, pair metadata), by CSV path. Kept in study.json beside the
    settings, not in them, so that studies made before it was recorded stay the same study
    (their results.json does not change) and are checked from their next run on."""
    out = {}
    for csv in (st.data, *(e[1] for e in st.eval_data)):
        meta = meta_path(csv)
        out[csv] = {"meta": str(meta), "meta_sha256": sha256(meta)}
    return out


def _check_inputs(out: Path, doc: dict[str, Any], now: dict[str, dict[str, str]]) -> None:
    """A data set's meta.json changed since the study started: refused by name, as
    ``training.sac.run --resume`` refuses it (finished training runs hold the old site; new
    fits and evaluations would use the new one)."""
    for csv, old in (doc.get("inputs") or {}).items():
        new = now.get(csv)
        if new is not None and old.get("meta_sha256") and new["meta_sha256"] != old["meta_sha256"]:
            raise StudyError(f"--out {out}: data set {csv}: its meta.json {new['meta']} changed since the "
                             "study started (sha256 differs from the one in "
                             f"{out / STUDY_JSON}); its finished tasks were made with the old site and pair "
                             "metadata; nothing was written. Put the file back or choose a new --out")


def check_out(out: Path, st: StudySettings) -> dict[str, Any] | None:
    """``--out`` is new, empty, or this study (same settings and data files), and can be
    written; returns its study.json."""
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out} exists and is not a folder; nothing was written")
    try:
        check_writable(out, "--out")
    except DestinationError as e:
        raise StudyError(str(e)) from None
    if not out.is_dir() or not any(out.iterdir()):
        return None
    sj = out / STUDY_JSON
    try:
        doc = json.loads(sj.read_text(encoding="utf-8")) if sj.is_file() else None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        doc = None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise StudyError(f"--out {out} is not empty and holds no study ({STUDY_JSON} missing or "
                         "of another format); nothing was written. Choose a new or empty folder")
    diff = setting_differences(doc.get("settings", {}), st.to_dict())
    if diff:
        old, new = doc["settings"], st.to_dict()
        parts = [f"{k}: {old.get(k)!r} in {sj}, {new.get(k)!r} now" for k in diff]
        raise StudyError(f"--out {out} holds this study with other settings ({'; '.join(parts)}); "
                         "re-run with the same settings or choose a new --out")
    _check_inputs(out, doc, inputs(st))
    return doc


def _speaks_grpc(sock: socket.socket, deadline: float) -> bool:
    """Whether the peer answers HTTP/2's preface with a SETTINGS frame (as gRPC does)."""
    sock.sendall(_H2_PREFACE)
    head = b""
    while len(head) < 9:
        sock.settimeout(max(deadline - time.monotonic(), 0.01))
        chunk = sock.recv(9 - len(head))
        if not chunk:
            return False
        head += chunk
    return head[3] == 0x04 and int.from_bytes(head[5:9], "big") & 0x7FFFFFFF == 0


def check_address(address: str) -> None:
    """Fail fast (seconds, not Ray's minute-long retries) when nothing listens there, or
    when what listens does not speak gRPC as a Ray head node's GCS does (``ray.init``
    would retry against it for minutes, spamming the log). With ``RAY_USE_TLS`` the GCS
    speaks TLS first, so only the TCP connection is checked."""
    host, _, port = address.rpartition(":")
    deadline = time.monotonic() + ADDRESS_TIMEOUT_S
    try:
        sock = socket.create_connection((host, int(port)), timeout=ADDRESS_TIMEOUT_S)
    except OSError as e:
        raise StudyError(f"--ray-address {address}: cannot reach a Ray head node there ({e}); "
                         "start one with `ray start --head` or leave the option out") from e
    if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
        sock.close()
        return
    try:
        ok, why = _speaks_grpc(sock, deadline), "it answered, but not in gRPC"
    except TimeoutError:
        ok, why = False, f"no answer within {ADDRESS_TIMEOUT_S:.0f} s"
    except OSError as e:
        ok, why = False, f"{type(e).__name__}: {e}"
    finally:
        sock.close()
    if not ok:
        raise StudyError(f"--ray-address {address}: something listens there, but it is not a Ray head "
                         f"node ({why}); give the port of the head's GCS (`ray start --head "
                         "--port=PORT`, 6379 by default); nothing was written")


def _require_context(context_k: int, data: Any, where: str) -> None:
    """With ``--train-context-k K > 0`` every run observes context pedestrians, so its fits
    and evaluations roll out each pair's own crowd: a set without context tracks (``data``,
    loaded from ``where``) cannot be scored by them, and is refused now rather than hours
    later in its evaluation task."""
    try:
        require_context(data, f"--train-context-k {context_k}", where)
    except NoContextError as e:
        raise StudyError(str(e)) from None


def check_input(a: argparse.Namespace) -> tuple[StudySettings, dict[str, Any] | None]:
    """All checks, in order (options and data, ``--out``, the Ray address); the settings
    and the study.json already in ``--out`` (None for a new study). Writes nothing."""
    st = settings_from_args(a)
    old = check_out(Path(a.out), st)
    if a.ray_address:
        check_address(a.ray_address)
    return st, old
