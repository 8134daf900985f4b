"""Operator station core (no rclpy): page messages, state -> page JSON, rate limit, control, study.

Everything the browser sends goes through :func:`parse_message` (size, JSON, schema,
finite numbers, ranges); a message that fails raises :class:`Rejected` with one of
:data:`REJECT_REASONS`, which the node counts (``/diagnostics`` and the page) and
drops. Nothing a page sends can raise anything else.

Page -> station messages (JSON objects, at most ``Limits.max_message_bytes`` bytes,
no other keys than listed)::

    {"type": "claim"}                        take control (first come; refused while another page holds it)
    {"type": "release"}                      give control back
    {"type": "input", "yaw": 0.12, "seq": 7} the operator's device yaw EF_t (rad, |yaw| <= yaw_limit);
                                             "seq" (int >= 0) optional, echoed in the state
    {"type": "study", "action": "configure", "subject": "S01", "condition": "on",
     "scene": "discrete", "trials": 5, "trial_duration": 60}   every field but action optional
    {"type": "study", "action": "start" | "next" | "stop"}
    {"type": "ping", "t": 123.4}             answered with {"type": "pong", "t": ...}

Station -> page: ``{"type": "config", ...}`` once on connect (:func:`page_config`),
``{"type": "state", ...}`` at the display rate (:func:`page_state`), replies
``{"type": "control", ...}``, ``{"type": "rejected", "reason": ..., "detail": ...}``.

The game screen (Fig. 5b): the red dot is the cube's orientation relative to the
target, ``d = wrap(object yaw - goal)`` (rad); its horizontal position on the screen
is ``x = d / (|d| + a0)`` in (-1, 1) of the screen's radius: linear near the target,
compressed far from it, so that the regions are visible at the paper's thresholds.
The regions are concentric discs of radius ``m(θ_s)`` (white, Target Reached) and
``m(θ_n)`` (blue, Near Target) with ``m(a) = a / (a + a0)``; green (Far From Target)
is beyond. ``a0`` puts θ_n at :data:`NEAR_RADIUS` of the radius. The dot is in the
white disc exactly when the game counts the step as WHITE (:func:`bihap_eval.game.rules.region_of`).
"""
from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from bihap_eval.game.rules import SCENES, GameConfig, Region, region_of, wrap_angle

# ------------------------------------------------------------------ topics (DESIGN.md)
TARGET_TOPIC = "/bihap/end_effect_target"   #: EF_t, geometry_msgs/PoseStamped (published from the page)
POSE_TOPIC = "/bihap/object/pose"           #: cube pose (geometry_msgs/PoseStamped)
GOAL_TOPIC = "/bihap/task/goal"             #: the game's target (geometry_msgs/PoseStamped)
SCORE_TOPIC = "/bihap/game/score"           #: bihap_msgs/GameScore
FEEDBACK_STATE_TOPIC = "/bihap/feedback/state"      #: bihap_msgs/FeedbackState
FEEDBACK_COMMAND_TOPIC = "/bihap/feedback/command"  #: bihap_msgs/FeedbackCommand
DEVICE_STATE_TOPIC = "/bihap/device/state"  #: bihap_msgs/DeviceState
HAND_YAW_TOPIC = "/bihap/operator/hand_yaw"  #: std_msgs/Float64: the emulated device's hand input

#: Why a page message was dropped (each one is counted).
REJECT_REASONS: tuple[str, ...] = (
    "oversized",       # more bytes than Limits.max_message_bytes
    "malformed",       # not UTF-8 JSON, or not a JSON object
    "schema",          # unknown type, missing/unknown field, wrong field type or value
    "non_finite",      # NaN or +-Infinity where a number is expected
    "out_of_range",    # a number or string outside its range
    "rate_limited",    # more inputs than the rate limit lets through
    "not_controller",  # input or study action from a page that does not hold control
    "input_disabled",  # input while a device bridge is the EF_t source (display only)
    "study_refused",   # a study action not possible in the current phase
)
#: Task states of bihap_msgs/TaskState, by value.
TASK_STATES: tuple[str, ...] = ("UNKNOWN", "REACHED", "NEAR", "FAR", "OVERSHOOT", "FAILURE")
#: Region names as the paper's screen says them.
REGION_LABELS = {Region.WHITE: "Target Reached", Region.BLUE: "Near Target", Region.GREEN: "Far From Target"}
#: Screen radius fraction at which θ_n is drawn.
NEAR_RADIUS = 0.4
#: Subject ids: also part of file names, so a strict alphabet.
SUBJECT_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
CONDITIONS = ("on", "off")
#: Who played, as a trial's metadata says: a person at the page, or a script/model driving it.
OPERATORS = ("people", "simulated operators")
STUDY_ACTIONS = ("configure", "start", "next", "stop")
#: Input sources: the page publishes EF_t / turns the emulated device's hand / only displays.
SOURCE_PAGE, SOURCE_EMULATED_HAND, SOURCE_DEVICE = "page", "emulated_hand", "device"


class Rejected(ValueError):
    """A page message that is dropped; ``reason`` is one of :data:`REJECT_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        assert reason in REJECT_REASONS, reason
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class Limits:
    """Bounds on what a page may send."""

    max_message_bytes: int = 1024     #: larger messages are dropped (``oversized``)
    yaw_limit: float = math.pi / 2    #: |EF_t yaw| bound (rad): a wrist turns about +-90 deg
    max_trials: int = 100             #: trials per study session
    max_trial_duration: float = 3600.0  #: scored length of a trial (s)
    max_seq: int = 2**53              #: "seq" bound (exact in a JSON double)


# ------------------------------------------------------------------ message validation
def _finite_number(msg: Mapping[str, Any], key: str, lo: float, hi: float) -> float:
    v = msg[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise Rejected("schema", f"{key} must be a number")
    v = float(v)
    if not math.isfinite(v):
        raise Rejected("non_finite", f"{key} must be finite")
    if not lo <= v <= hi:
        raise Rejected("out_of_range", f"{key} must be in [{lo:g}, {hi:g}], got {v:g}")
    return v


def _integer(msg: Mapping[str, Any], key: str, lo: int, hi: int) -> int:
    v = msg[key]
    if isinstance(v, float) and not math.isfinite(v):
        raise Rejected("non_finite", f"{key} must be finite")
    if isinstance(v, bool) or not isinstance(v, int):
        raise Rejected("schema", f"{key} must be an integer")
    if not lo <= v <= hi:
        raise Rejected("out_of_range", f"{key} must be in [{lo}, {hi}], got {v}")
    return int(v)


def _choice(msg: Mapping[str, Any], key: str, choices: tuple[str, ...]) -> str:
    v = msg[key]
    if not isinstance(v, str):
        raise Rejected("schema", f"{key} must be a string")
    if v not in choices:
        raise Rejected("out_of_range", f"{key} must be one of {', '.join(choices)}")
    return v


def _keys(msg: Mapping[str, Any], required: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    missing = [k for k in required if k not in msg]
    if missing:
        raise Rejected("schema", f"{msg['type']}: missing {', '.join(missing)}")
    extra = sorted(set(msg) - set(required) - set(optional) - {"type"})
    if extra:
        raise Rejected("schema", f"{msg['type']}: unknown field(s) {', '.join(extra[:5])}")


def parse_message(raw: str | bytes, limits: Limits = Limits()) -> dict[str, Any]:
    """The validated message (a new dict of plain values); :class:`Rejected` otherwise."""
    size = len(raw.encode("utf-8", "surrogatepass")) if isinstance(raw, str) else len(raw)
    if size > limits.max_message_bytes:
        raise Rejected("oversized", f"{size} bytes > {limits.max_message_bytes}")
    try:
        msg = json.loads(raw)
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise Rejected("malformed", f"not JSON ({type(exc).__name__})") from None
    if not isinstance(msg, dict):
        raise Rejected("malformed", "not a JSON object")
    kind = msg.get("type")
    if not isinstance(kind, str):
        raise Rejected("schema", "no string 'type'")
    if kind in ("claim", "release"):
        _keys(msg, ())
        return {"type": kind}
    if kind == "input":
        _keys(msg, ("yaw",), ("seq",))
        out: dict[str, Any] = {"type": kind, "yaw": _finite_number(msg, "yaw", -limits.yaw_limit, limits.yaw_limit)}
        if "seq" in msg:
            out["seq"] = _integer(msg, "seq", 0, limits.max_seq)
        return out
    if kind == "ping":
        _keys(msg, ("t",))
        return {"type": kind, "t": _finite_number(msg, "t", -1e15, 1e15)}
    if kind == "study":
        _keys(msg, ("action",), ("subject", "condition", "scene", "trials", "trial_duration"))
        action = _choice(msg, "action", STUDY_ACTIONS)
        out = {"type": kind, "action": action}
        if action != "configure" and len(msg) > 2:
            raise Rejected("schema", f"study {action}: takes no other field")
        if "subject" in msg:
            s = msg["subject"]
            if not isinstance(s, str):
                raise Rejected("schema", "subject must be a string")
            if not SUBJECT_RE.match(s):
                raise Rejected("out_of_range", "subject: 1-32 of A-Z a-z 0-9 _ -")
            out["subject"] = s
        if "condition" in msg:
            out["condition"] = _choice(msg, "condition", CONDITIONS)
        if "scene" in msg:
            out["scene"] = _choice(msg, "scene", SCENES)
        if "trials" in msg:
            out["trials"] = _integer(msg, "trials", 1, limits.max_trials)
        if "trial_duration" in msg:
            out["trial_duration"] = _finite_number(msg, "trial_duration", 1.0, limits.max_trial_duration)
        return out
    raise Rejected("schema", f"unknown type {kind[:32]!r}")


# ------------------------------------------------------------------ rate limit, control
class TokenBucket:
    """Lets ``rate`` events per second through on average, bursts of ``burst``."""

    def __init__(self, rate: float, burst: float, clock: Callable[[], float] = time.monotonic) -> None:
        if not (rate > 0 and burst >= 1):
            raise ValueError("rate must be > 0 and burst >= 1")
        self.rate, self.burst, self._clock = float(rate), float(burst), clock
        self._tokens = float(burst)
        self._t = clock()

    def allow(self) -> bool:
        """Take one token; False when none is left (the event is to be dropped)."""
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate)
        self._t = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class ControlArbiter:
    """One controlling page at a time: the first to claim; the others watch."""

    def __init__(self) -> None:
        self.controller: str | None = None

    def claim(self, client: str) -> bool:
        """Take control if free (or already held by ``client``)."""
        if self.controller is None or self.controller == client:
            self.controller = client
            return True
        return False

    def release(self, client: str) -> bool:
        """Give control back (only the controller can); True when it was released."""
        if self.controller == client:
            self.controller = None
            return True
        return False

    def is_controller(self, client: str) -> bool:
        """``client`` holds control."""
        return self.controller is not None and self.controller == client


def input_source(device_present: bool, hand_topic: str) -> str:
    """Where the page's input goes: EF_t (no device), the emulated hand, or nowhere (display only)."""
    if not device_present:
        return SOURCE_PAGE
    return SOURCE_EMULATED_HAND if hand_topic else SOURCE_DEVICE


SOURCE_TEXT = {
    SOURCE_PAGE: "the page is the operator's device: it publishes EF_t",
    SOURCE_EMULATED_HAND: "a device bridge publishes EF_t; the page turns the emulated device",
    SOURCE_DEVICE: "a device bridge publishes EF_t; the page only displays",
}


# ------------------------------------------------------------------ game screen geometry
def screen_scale(theta_n: float) -> float:
    """a0 of the map m(a) = a / (a + a0) that puts θ_n at :data:`NEAR_RADIUS`."""
    return theta_n * (1.0 / NEAR_RADIUS - 1.0)


def screen_map(d: float, a0: float) -> float:
    """Screen position in (-1, 1) of an orientation difference ``d`` (rad); NaN stays NaN."""
    if not math.isfinite(d):
        return math.nan
    return d / (abs(d) + a0)


def game_geometry(cfg: GameConfig) -> dict[str, float]:
    """What the page needs to draw the regions of the game ``cfg``."""
    a0 = screen_scale(cfg.theta_n)
    return {"theta_s": cfg.theta_s, "theta_n": cfg.theta_n, "fit_tolerance": cfg.fit_tolerance,
            "a0": a0, "white_radius": screen_map(cfg.theta_s, a0), "blue_radius": screen_map(cfg.theta_n, a0),
            "trial_duration": cfg.trial_duration, "warmup": cfg.warmup}


# ------------------------------------------------------------------ live state -> page JSON
def _r(x: Any, nd: int = 4) -> float | None:
    """Rounded float for JSON; None for missing or non-finite."""
    if x is None:
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return round(x, nd) if math.isfinite(x) else None


@dataclass
class LiveState:
    """Latest values from the topics (written by ROS callbacks, read by the display loop)."""

    goal_yaw: float = math.nan
    object_yaw: float = math.nan
    target_yaw: float = math.nan          #: EF_t as last seen on the topic (any publisher)
    page_yaw: float = 0.0                 #: EF_t the controlling page last asked for
    page_seq: int = -1
    pose_count: int = 0
    score: dict[str, Any] | None = None   #: GameScore fields
    feedback_state: dict[str, Any] | None = None
    feedback_command: dict[str, Any] | None = None
    device_state: dict[str, Any] | None = None
    t_pose: float = math.nan              #: monotonic receipt times
    t_score: float = math.nan


def dot_of(goal_yaw: float, object_yaw: float, cfg: GameConfig) -> dict[str, Any]:
    """The red dot: error e = wrap(goal - yaw), region, screen x (see the module docstring)."""
    if not (math.isfinite(goal_yaw) and math.isfinite(object_yaw)):
        return {"error": None, "x": None, "region": None, "label": "no pose"}
    e = wrap_angle(goal_yaw - object_yaw)
    reg = region_of(e, cfg.theta_s, cfg.theta_n)
    return {"error": _r(e, 5), "x": _r(screen_map(-e, screen_scale(cfg.theta_n)), 5), "region": reg.name.lower(),
            "label": REGION_LABELS[reg]}


def page_state(live: LiveState, cfg: GameConfig, *, now: float, control: Mapping[str, Any],
               study: Mapping[str, Any], counters: Mapping[str, Any]) -> dict[str, Any]:
    """The ``state`` message (one per display tick); ``control`` is patched per client."""
    s = live.score
    fs = live.feedback_state
    fc = live.feedback_command
    ds = live.device_state
    out: dict[str, Any] = {
        "type": "state",
        "goal": _r(live.goal_yaw), "object_yaw": _r(live.object_yaw), "target_yaw": _r(live.target_yaw),
        "page_yaw": _r(live.page_yaw), "page_seq": live.page_seq,
        "dot": dot_of(live.goal_yaw, live.object_yaw, cfg),
        "game": game_geometry(cfg),   # in every state: the game's config may arrive after the page
        "pose_age": _r(now - live.t_pose, 3),
        "score": None if s is None else {
            "fit_count": int(s["fit_count"]), "targets_completed": int(s["targets_completed"]),
            "elapsed": _r(s["elapsed"], 3), "finished": bool(s["finished"]), "trial": int(s["trial"]),
            "scene": str(s["scene"]), "region": Region(int(s["region"])).name.lower()
            if int(s["region"]) in (0, 1, 2) else None, "error": _r(s["error"], 5),
            "age": _r(now - live.t_score, 3)},
        "feedback": None if fs is None else {
            "state": TASK_STATES[fs["state"]] if 0 <= fs["state"] < len(TASK_STATES) else str(fs["state"]),
            "error": _r(fs["error"], 5), "error_rate": _r(fs["error_rate"]), "workload": _r(fs["workload"]),
            "theta_s": _r(fs["theta_s"], 5), "theta_n": _r(fs["theta_n"], 5), "torque": _r(fs["torque"], 6),
            "vibration_amplitude": _r(fs["vibration_amplitude"], 3), "inputs_valid": bool(fs["inputs_valid"])},
        "command": None if fc is None else {
            "torque": _r(fc["torque"], 6), "vibration_amplitude": _r(fc["vibration_amplitude"], 3),
            "vibration_frequency": _r(fc["vibration_frequency"], 1)},
        "device": None if ds is None else {
            "connected": bool(ds["connected"]), "flywheel_speed": _r(ds["flywheel_speed"], 2),
            "torque_command": _r(ds["torque_command"], 6), "torque_estimate": _r(ds["torque_estimate"], 6)},
        "control": dict(control), "study": dict(study), "counters": dict(counters),
    }
    return out


def page_config(cfg: GameConfig, *, client: str, limits: Limits, display_rate: float, input_rate: float,
                source: str, torque_range: float, version: str = "1") -> dict[str, Any]:
    """The ``config`` message sent once when a page connects (and when the game config changes)."""
    return {"type": "config", "version": version, "client": client, "game": game_geometry(cfg),
            "scene": cfg.scene, "yaw_limit": limits.yaw_limit, "display_rate": display_rate,
            "input_rate": input_rate, "source": source, "source_text": SOURCE_TEXT[source],
            "torque_range": torque_range, "scenes": list(SCENES), "conditions": list(CONDITIONS),
            "max_trials": limits.max_trials, "max_message_bytes": limits.max_message_bytes}


# ------------------------------------------------------------------ the study (trial sequence)
IDLE, COUNTDOWN, RUNNING, FINISHING, TRIAL_DONE, DONE = (
    "idle", "countdown", "running", "finishing", "trial_done", "done")


@dataclass
class StudySettings:
    """One session: a subject, a condition, a scene, ``trials`` trials of ``trial_duration`` s."""

    subject: str = "S01"
    condition: str = "on"
    scene: str = "discrete"
    trials: int = 5
    trial_duration: float = 60.0

    def validate(self, limits: Limits = Limits()) -> None:
        """ValueError naming a bad field."""
        if not SUBJECT_RE.match(self.subject):
            raise ValueError(f"subject must be 1-32 of A-Z a-z 0-9 _ -, got {self.subject!r}")
        if self.condition not in CONDITIONS:
            raise ValueError(f"condition must be one of {CONDITIONS}, got {self.condition!r}")
        if self.scene not in SCENES:
            raise ValueError(f"scene must be one of {SCENES}, got {self.scene!r}")
        if not 1 <= int(self.trials) <= limits.max_trials:
            raise ValueError(f"trials must be in [1, {limits.max_trials}], got {self.trials!r}")
        if not (math.isfinite(self.trial_duration) and 0.04 <= self.trial_duration <= limits.max_trial_duration):
            raise ValueError(f"trial_duration must be in [0.04, {limits.max_trial_duration:g}] s, "
                             f"got {self.trial_duration!r}")


@dataclass
class TrialRun:
    """One trial as it ran."""

    session_trial: int         #: 1..trials within the session
    game_trial: int            #: GameScore.trial (unique over the station's lifetime)
    seed: int
    bag: str = ""
    outcome: str = ""          #: "completed" | "aborted"
    fit_count: int | None = None
    targets_completed: int | None = None


@dataclass
class Action:
    """Something the node has to do for the study (the core never touches ROS)."""

    kind: str                  #: "open_bag" | "apply_condition" | "start_game" | "close_bag"
    args: dict[str, Any] = field(default_factory=dict)


class Study:
    """The trial sequence of a session: start / next / stop with a countdown.

    Phases: ``idle`` -> (start) ``countdown`` -> (countdown over and the recorder
    ready) ``running`` (the game restarted with this trial's config and seed) -> (the
    game's final score of this trial) ``finishing`` -> (the bag has the final score)
    ``trial_done`` -> (next) ``countdown`` ... -> after the last trial ``done``. ``stop``
    aborts a trial in countdown/running (its bag is closed, marked aborted) and ends
    the session (``done``). ``configure`` only in ``idle``/``done`` (a new session).

    Trial k (1-based) of a session has seed ``seed_base + k - 1`` whatever the
    condition, so feedback on/off sessions of a subject see the same targets (as the
    simulated operators' trials do). ``game_trial`` counts every trial the station
    started, so no two trials of one station run share a GameScore.trial index.
    """

    def __init__(self, settings: StudySettings, game: GameConfig, *, countdown: float, seed_base: int,
                 limits: Limits = Limits(), first_game_trial: int = 1, operators: str = "people") -> None:
        settings.validate(limits)
        if operators not in OPERATORS:
            raise ValueError(f"operators must be one of {OPERATORS}, got {operators!r}")
        self.operators = operators
        self.settings = settings
        self.game_base = game
        self.countdown = float(countdown)
        self.seed_base = int(seed_base)
        self.limits = limits
        self.phase = IDLE
        self.runs: list[TrialRun] = []
        self.countdown_end = math.nan
        self.finish_seen_at = math.nan
        self._next_game_trial = int(first_game_trial)
        self.message = "configure the session, then start"

    # ---------------------------------------------------------------- queries
    @property
    def current(self) -> TrialRun | None:
        """The trial in progress or last run."""
        return self.runs[-1] if self.runs else None

    def game_config(self) -> GameConfig:
        """The game config of this session's trials."""
        return self.game_base.replace(scene=self.settings.scene, trial_duration=float(self.settings.trial_duration))

    def metadata(self, run: TrialRun, git_revision: str) -> dict[str, Any]:
        """The trial's metadata, stored in its bag (``bihap.station.trial``)."""
        st = self.settings
        return {"operators": self.operators, "subject": st.subject, "condition": st.condition,
                "feedback": st.condition, "scene": st.scene, "trial": run.session_trial, "trials": st.trials,
                "game_trial": run.game_trial, "seed": run.seed, "game_config": self.game_config().as_dict(),
                "git_revision": git_revision, "date": time.strftime("%Y-%m-%d %H:%M:%S")}

    def view(self, now: float) -> dict[str, Any]:
        """The study part of the page state."""
        st, cur = self.settings, self.current
        left = self.countdown_end - now if self.phase == COUNTDOWN else None
        return {"phase": self.phase, "subject": st.subject, "condition": st.condition, "scene": st.scene,
                "trials": st.trials, "trial_duration": st.trial_duration, "trial": cur.session_trial if cur else 0,
                "game_trial": cur.game_trial if cur else None,
                "countdown": _r(max(left, 0.0), 2) if left is not None else None,
                "bag": cur.bag if cur else "", "message": self.message,
                "done": [{"trial": r.session_trial, "outcome": r.outcome, "fit_count": r.fit_count}
                         for r in self.runs if r.outcome]}

    # ---------------------------------------------------------------- commands
    def configure(self, **changes: Any) -> None:
        """Change the session settings (idle / done only); ValueError when refused."""
        if self.phase not in (IDLE, DONE):
            raise ValueError(f"cannot configure while {self.phase}")
        new = StudySettings(**{**self.settings.__dict__, **changes})
        new.validate(self.limits)
        self.settings = new
        if self.phase == DONE:
            self.phase, self.runs = IDLE, []
        self.message = (f"session: subject {new.subject}, feedback {new.condition}, {new.scene}, {new.trials} trials "
                        f"of {new.trial_duration:g} s")

    def start(self, now: float) -> list[Action]:
        """Start the session's first trial (idle / done: a new session with the same settings)."""
        if self.phase not in (IDLE, DONE):
            raise ValueError(f"cannot start while {self.phase}")
        self.runs = []
        return self._begin(now)

    def next(self, now: float) -> list[Action]:
        """Start the next trial (after one has finished)."""
        if self.phase != TRIAL_DONE:
            raise ValueError(f"next needs a finished trial (phase {self.phase})")
        return self._begin(now)

    def stop(self, now: float) -> list[Action]:
        """Abort the trial in progress (its bag is kept, marked aborted) and end the session."""
        if self.phase in (COUNTDOWN, RUNNING, FINISHING):
            cur = self.current
            assert cur is not None
            cur.outcome = "aborted"
            self.phase = DONE
            self.message = f"trial {cur.session_trial} aborted; session ended"
            return [Action("close_bag", {"outcome": "aborted"})]
        if self.phase == TRIAL_DONE:
            self.phase = DONE
            self.message = "session ended"
            return []
        raise ValueError(f"nothing to stop (phase {self.phase})")

    def _begin(self, now: float) -> list[Action]:
        k = len(self.runs) + 1
        run = TrialRun(session_trial=k, game_trial=self._next_game_trial, seed=self.seed_base + k - 1)
        self._next_game_trial += 1
        self.runs.append(run)
        self.phase = COUNTDOWN
        self.countdown_end = now + self.countdown
        self.message = f"trial {k} of {self.settings.trials}: get ready"
        return [Action("apply_condition", {"condition": self.settings.condition}),
                Action("open_bag", {"run": run})]

    # ---------------------------------------------------------------- events
    def tick(self, now: float, recorder_ready: bool) -> list[Action]:
        """Time passes: the countdown ends once it is over and the recorder is ready."""
        if self.phase == COUNTDOWN and now >= self.countdown_end:
            if not recorder_ready:
                self.message = "waiting for the recorder"
                return []
            cur = self.current
            assert cur is not None
            self.phase = RUNNING
            self.message = f"trial {cur.session_trial} of {self.settings.trials}"
            return [Action("start_game", {"config": self.game_config(), "seed": cur.seed,
                                          "game_trial": cur.game_trial})]
        return []

    def on_score(self, trial: int, finished: bool, fit_count: int, targets_completed: int, now: float) -> None:
        """A GameScore; the final one of the running trial moves it to ``finishing``."""
        cur = self.current
        if self.phase == RUNNING and cur is not None and trial == cur.game_trial and finished:
            cur.fit_count, cur.targets_completed = int(fit_count), int(targets_completed)
            self.phase = FINISHING
            self.finish_seen_at = now
            self.message = f"trial {cur.session_trial}: {fit_count} points"

    def on_bag_has_final(self) -> list[Action]:
        """The recorder has the final score: close the bag; the trial is done."""
        if self.phase != FINISHING:
            return []
        cur = self.current
        assert cur is not None
        cur.outcome = "completed"
        last = cur.session_trial >= self.settings.trials
        self.phase = DONE if last else TRIAL_DONE
        self.message = (f"trial {cur.session_trial}: {cur.fit_count} points; "
                        + ("session done" if last else "press next for the next trial"))
        return [Action("close_bag", {"outcome": "completed"})]


__all__ = [
    "Action", "COUNTDOWN", "CONDITIONS", "OPERATORS", "ControlArbiter", "DONE", "FINISHING", "IDLE", "LiveState",
    "Limits",
    "REJECT_REASONS", "RUNNING", "Rejected", "SOURCE_DEVICE", "SOURCE_EMULATED_HAND", "SOURCE_PAGE", "Study",
    "StudySettings", "TRIAL_DONE", "TokenBucket", "TrialRun", "dot_of", "game_geometry", "input_source",
    "page_config", "page_state", "parse_message", "screen_map", "screen_scale",
]
