"""Request and response models of the API (with the examples shown in the OpenAPI document)."""
from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .library import SUCCESSION_METHODS, TRANSFER_METHODS, WARPS, transfer_help

NEXT_DESCRIPTION = "URL of the next page (absent on the last page; also in the `Link: rel=\"next\"` header)"

ClipId = Annotated[str, Field(min_length=1, max_length=64, examples=["c_3f9a01b2c4d5e6f7"])]
# `input` is a Python builtin, so generated Python clients (openapi-python-client) name the field `input_`;
# the JSON name stays `input` (and `locomotion.client` takes it as `input`).
InputClip = Annotated[str, Field(min_length=1, max_length=64, examples=["c_3f9a01b2c4d5e6f7"],
                                 description="id of the clip to work on (generated Python clients call this "
                                             "field `input_`: `input` is a Python builtin)")]
BvhLayout = Literal["source", "rotations"]
ResultLayout = Annotated[BvhLayout | None, Field(description="BVH layout of the result: source (the input's channels, "
                                                             "the default) or rotations (root 6 channels, OFFSET 0; "
                                                             "other joints rotations only: three.js, Blender and "
                                                             "bvhio read it alike)")]
JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
Origin = Literal["upload", "example", "job"]


def _examples(*examples: dict) -> ConfigDict:
    return ConfigDict(json_schema_extra={"examples": list(examples)})


class Problem(BaseModel):
    """An RFC 9457 problem document (media type application/problem+json)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "type": "/problems/invalid-bvh", "title": "The upload is not valid BVH", "status": 422,
        "detail": "walk.bvh: line 12: unknown channel 'Wrotation' on joint 'Hips'", "line": 12,
        "instance": "/v1/sessions/s_1a2b3c4d5e6f7a8b/clips"}]})

    type: str = Field(description="URI reference naming the kind of problem")
    title: str
    status: int
    detail: str
    instance: str | None = None
    line: int | None = Field(None, description="BVH line of a parse error (1-based)")
    errors: list[dict[str, Any]] | None = Field(None, description="each validation error: loc, msg, type")


class Health(BaseModel):
    """Liveness and a few figures."""

    model_config = _examples({"status": "ok", "version": "0.1.0", "workers": 2, "jobs_running": 0,
                              "examples": 12})

    status: Literal["ok"]
    version: str
    workers: int = Field(description="size of the job process pool")
    jobs_running: int
    examples: int = Field(description="clips in the example library a new session gets")


# --- sessions ---------------------------------------------------------------------------------
class SessionCreated(BaseModel):
    """A new session; `token` is shown only here: send it as `Authorization: Bearer <token>`."""

    model_config = _examples({"id": "s_1a2b3c4d5e6f7a8b", "token": "q7Zb0v3K9yXn2m1L5sT8uR4wP6eA0cD3fG7hJ2kM9nQ",
                              "created_at": "2024-05-01T12:00:00Z", "expires_at": "2024-05-08T12:00:00Z",
                              "clips": 12})

    id: str
    token: str
    created_at: datetime
    expires_at: datetime
    clips: int = Field(description="clips in the session (the example library unless ?examples=false)")


class SessionInfo(BaseModel):
    """A session's lifetime and contents."""

    model_config = _examples({"id": "s_1a2b3c4d5e6f7a8b", "created_at": "2024-05-01T12:00:00Z",
                              "expires_at": "2024-05-08T12:00:00Z", "clips": 13, "jobs": 2})

    id: str
    created_at: datetime
    expires_at: datetime
    clips: int
    jobs: int


# --- clips ------------------------------------------------------------------------------------
_STANCE_EXAMPLE = {"foot": "left", "ss": 3, "ms": 12, "es": 21, "strike": "heel"}
_ANALYSIS_EXAMPLE = {
    "frames": 120, "fps": 30.0, "leg_length": 86.1, "up_axis": "y",
    "stances": [_STANCE_EXAMPLE, {"foot": "right", "ss": 19, "ms": 28, "es": 37, "strike": "heel"}],
    "phases": [{"foot": "left", "fs": 3, "ff": 9, "po": 6}],
    "cycle": {"foot": "left", "start": 3, "end": 35}, "cycle_error": None,
    "rig": {"pelvis": "Hips", "left_ankle": "Foot_L", "right_ankle": "Foot_R"},
}
_INFO_EXAMPLE = {"frames": 120, "fps": 30.0, "duration": 4.0, "joints": 23, "channels": 138, "up_axis": "y",
                 "leg_length": 86.1, "units": "cm", "rig": {"pelvis": "Hips", "left_ankle": "Foot_L"}}
_CLIP_SUMMARY_EXAMPLE = {"id": "c_3f9a01b2c4d5e6f7", "name": "walk_tired", "origin": "upload",
                         "created_at": "2024-05-01T12:01:00Z", "size": 118212, "frames": 120, "fps": 30.0,
                         "duration": 4.0, "joints": 23, "source_job": None, "keytimes_overridden": False}


class Stance(BaseModel):
    """One foot stance, in 0-based frames of the clip: start (SS), mid (MS) and end (ES) of stance."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [_STANCE_EXAMPLE]})

    foot: str
    ss: int
    ms: int
    es: int
    strike: str | None = None
    steady: bool | None = Field(None, description="part of a regular run of stances (steady walking)")


class Cycle(BaseModel):
    """The loop cycle: from one stance start of `foot` to its next, in frames; `reason` says which stances
    it was built from and why."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [_ANALYSIS_EXAMPLE["cycle"]]})

    foot: str
    start: int
    end: int
    reason: str | None = None
    mirrored: bool = False


class Analysis(BaseModel):
    """Key times, foot phases and loop cycle of a clip (from `locomotion.pipeline.analyze_clip`)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [_ANALYSIS_EXAMPLE]})

    frames: int
    fps: float
    leg_length: float | None = None
    up_axis: str | None = None
    stances: list[Stance]
    phases: list[dict[str, Any]]
    cycle: Cycle | None = None
    cycle_error: str | None = None
    rig: dict[str, Any]


class ClipInfo(BaseModel):
    """What the clip is: size, rate, skeleton, axes, units and rig roles (joint names)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [_INFO_EXAMPLE]})

    frames: int
    fps: float
    duration: float
    joints: int
    channels: int
    up_axis: str | None = None
    leg_length: float | None = None
    units: str | None = None
    rig: dict[str, Any]


class ClipSummary(BaseModel):
    """A clip in the library listing."""

    model_config = _examples(_CLIP_SUMMARY_EXAMPLE)

    id: str
    name: str
    origin: Origin = Field(description="upload, example (the bundled library) or job (a job's result)")
    created_at: datetime
    size: int = Field(description="BVH size in bytes")
    frames: int
    fps: float
    duration: float
    joints: int
    source_job: str | None = Field(None, description="the job whose result this clip is")
    keytimes_overridden: bool = Field(description="true once PATCH .../keytimes replaced the detected stances")


class Clip(ClipSummary):
    """A clip with its metadata and analysis."""

    model_config = _examples({**_CLIP_SUMMARY_EXAMPLE, "roles": None, "info": _INFO_EXAMPLE,
                              "analysis": _ANALYSIS_EXAMPLE})

    roles: dict[str, str] | None = Field(None, description="rig roles given at upload (role -> joint name)")
    info: ClipInfo
    analysis: Analysis


class ClipList(BaseModel):
    """The session's clips, oldest first."""

    model_config = _examples({"items": [_CLIP_SUMMARY_EXAMPLE],
                              "next": "/v1/sessions/s_1a2b3c4d5e6f7a8b/clips?limit=1&offset=1"})

    items: list[ClipSummary]
    next: str | None = Field(None, description=NEXT_DESCRIPTION)


class ClipFromJob(BaseModel):
    """Add a finished job's result to the library."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"from_job": "j_9c8b7a6f5e4d3c2b", "name": "walk_normal_with_tired_timing"}]})

    from_job: str = Field(min_length=1, max_length=64)
    name: str | None = Field(None, min_length=1, max_length=200)


class StanceOverride(BaseModel):
    """A stance given by hand, in 0-based frames: ss <= ff <= ms <= ho <= es (ff and ho optional)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [_STANCE_EXAMPLE]})

    foot: Literal["left", "right"]
    ss: int = Field(ge=0, le=10_000_000, description="start of stance")
    ff: int | None = Field(None, ge=0, le=10_000_000, description="foot flat (default: ss)")
    ms: int = Field(ge=0, le=10_000_000, description="mid-stance")
    ho: int | None = Field(None, ge=0, le=10_000_000, description="heel off (default: ms)")
    es: int = Field(ge=0, le=10_000_000, description="end of stance")
    strike: Literal["heel", "toe"] | None = None

    @model_validator(mode="after")
    def _ordered(self) -> "StanceOverride":
        times = [self.ss, self.ff if self.ff is not None else self.ss, self.ms,
                 self.ho if self.ho is not None else self.ms, self.es]
        if times != sorted(times):
            raise ValueError(f"{self.foot} stance needs ss <= ff <= ms <= ho <= es, got "
                             f"ss={self.ss} ff={self.ff} ms={self.ms} ho={self.ho} es={self.es}")
        return self


class KeytimesPatch(BaseModel):
    """Replace the detected stances (the analysis is recomputed); `null` goes back to detection."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"stances": [_STANCE_EXAMPLE, {"foot": "right", "ss": 19, "ms": 28, "es": 37}]}, {"stances": None}]})

    stances: list[StanceOverride] | None = Field(max_length=10000)


# --- jobs -------------------------------------------------------------------------------------
class TimingSource(BaseModel):
    """One timing source of a blend and its weight."""

    model_config = ConfigDict(extra="forbid")

    clip: ClipId
    weight: float = Field(1.0, gt=0, le=1000)


class CycleJob(BaseModel):
    """Build a seamless loop cycle of a clip (`locomotion cycle`)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"kind": "cycle", "input": "c_3f9a01b2c4d5e6f7", "repeat": 3}]})

    kind: Literal["cycle"]
    input: InputClip
    repeat: int = Field(1, ge=1, le=1000, description="copies of the cycle laid end to end")
    start_stance: int | None = Field(None, ge=0, le=10000, description="index of the stance the cycle starts at")
    layout: ResultLayout = None
    mirror_half: bool | None = Field(None, description="where a clip holds only half a gait cycle, loop it with "
                                                        "its left-right mirror (the report warns: the gait becomes "
                                                        "symmetric); off by default")

    def options(self) -> dict:
        return {"repeat": self.repeat, "start_stance": self.start_stance, "mirror_half": bool(self.mirror_half)}


class TransferJob(BaseModel):
    """Re-time `input` with the timing of `timing` (`locomotion transfer`)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"kind": "transfer", "input": "c_3f9a01b2c4d5e6f7", "timing": "c_0a1b2c3d4e5f6a7b", "cycles": 2},
        {"kind": "transfer", "input": "c_3f9a01b2c4d5e6f7", "method": "ratio", "shift": True, "scale": False,
         "timing": [{"clip": "c_0a1b2c3d4e5f6a7b", "weight": 0.7}, {"clip": "c_5e6f7a8b9c0d1e2f", "weight": 0.3}]}]})

    kind: Literal["transfer"]
    input: InputClip
    timing: ClipId | Annotated[list[TimingSource], Field(max_length=16)] = Field(
        default_factory=list, description="timing source clip id, or a weighted blend of several (none: `stretch` "
                                          "alone edits the input's own timing)")
    # Names, defaults, choices and help of the options are the library's TransferOptions (library.transfer_help).
    method: Literal[TRANSFER_METHODS] = Field("rhythm", description=transfer_help("method"))
    succession: Literal[SUCCESSION_METHODS] = Field("natural", description=transfer_help("succession"))
    warp: Literal[WARPS] = Field("paced", description=transfer_help("warp"))
    leg_timing: bool = Field(True, description=transfer_help("leg_timing"))
    pelvis: bool = Field(True, description=transfer_help("pelvis"))
    shift: bool = Field(True, description=transfer_help("shift"))
    scale: bool = Field(True, description=transfer_help("scale"))
    cycles: int = Field(1, ge=1, le=100, description=transfer_help("cycles"))
    stretch: dict[str, Annotated[float, Field(gt=0, le=100)]] | None = Field(None, description=transfer_help("stretch"))
    fps: float | None = Field(None, gt=0, le=1000, description=transfer_help("fps"))
    layout: ResultLayout = None
    mirror_half: bool | None = Field(None, description="where a clip holds only half a gait cycle, loop it with "
                                                        "its left-right mirror (the report warns: the gait becomes "
                                                        "symmetric); off by default")

    @model_validator(mode="after")
    def _something_to_do(self) -> "TransferJob":
        if not self.timing and not self.stretch:
            raise ValueError("give a timing source (clip id or blend), or a stretch to edit the input's own timing")
        return self

    def sources(self) -> list[dict]:
        if isinstance(self.timing, str):
            return [{"clip": self.timing, "weight": 1.0}]
        return [source.model_dump() for source in self.timing]

    def options(self) -> dict:
        return {"method": self.method, "shift": self.shift, "scale": self.scale, "cycles": self.cycles,
                "stretch": self.stretch, "fps": self.fps, "succession": self.succession, "warp": self.warp,
                "mirror_half": bool(self.mirror_half), "leg_timing": self.leg_timing, "pelvis": self.pelvis}


class SynthesizeJob(BaseModel):
    """Walk `input` along a path, its timing changing as the schedule says (`locomotion synthesize`).

    `path` and `schedule` are the JSON of the CLI's --path and --schedule files, with clip ids
    where the CLI has file names.
    """

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"kind": "synthesize", "input": "c_3f9a01b2c4d5e6f7",
         "path": {"points": [[0, 0], [300, 0], [500, 200]]},
         "schedule": [{"timing": "c_0a1b2c3d4e5f6a7b", "until": 0.5}, {"timing": "c_5e6f7a8b9c0d1e2f"}]}]})

    kind: Literal["synthesize"]
    input: InputClip
    path: dict[str, Any] = Field(description="the path on the ground plane, in the clip's units")
    schedule: list[dict[str, Any]] | dict[str, Any] = Field(description="which timing source (clip id) drives "
                                                                         "which part of the path")
    foot_lock: bool = Field(True, description="lock planted feet with leg IK")
    end: Literal["finish", "trim"] = Field("finish", description="finish the last cycle, or trim at the path end")
    handover: float | None = Field(None, ge=0, le=10, description="blend window between timing sources, seconds "
                                                                 "(default 0.25)")
    layout: ResultLayout = None
    mirror_half: bool | None = Field(None, description="where a clip holds only half a gait cycle, loop it with "
                                                        "its left-right mirror (the report warns: the gait becomes "
                                                        "symmetric); off by default")

    def options(self) -> dict:
        return {"foot_lock": self.foot_lock, "end": self.end, "handover": self.handover,
                "mirror_half": bool(self.mirror_half)}


JobRequest = Annotated[Union[CycleJob, TransferJob, SynthesizeJob], Field(discriminator="kind")]


class JobAccepted(BaseModel):
    """A job was queued; poll the URL in `Location`."""

    model_config = _examples({"id": "j_9c8b7a6f5e4d3c2b", "status": "queued"})

    id: str
    status: JobStatus


class Job(BaseModel):
    """A job's state; `result` and `report` are URLs once it succeeded."""

    model_config = _examples({
        "id": "j_9c8b7a6f5e4d3c2b", "kind": "transfer", "status": "running", "progress": 0.42,
        "message": "re-timing phases", "error": None, "created_at": "2024-05-01T12:02:00Z",
        "started_at": "2024-05-01T12:02:00Z", "finished_at": None,
        "params": {"kind": "transfer", "input": "c_3f9a01b2c4d5e6f7", "timing": "c_0a1b2c3d4e5f6a7b", "cycles": 2},
        "result": None, "report": None})

    id: str
    kind: Literal["cycle", "transfer", "synthesize"]
    status: JobStatus
    progress: float = Field(ge=0, le=1)
    message: str = ""
    error: str | None = None
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    params: dict[str, Any] = Field(description="the request that created the job")
    result: str | None = Field(None, description="URL of the result BVH (once succeeded)")
    report: str | None = Field(None, description="URL of the JSON report (once succeeded)")


class JobList(BaseModel):
    """The session's jobs, oldest first."""

    model_config = _examples({"items": [Job.model_config["json_schema_extra"]["examples"][0]]})

    items: list[Job]
    next: str | None = Field(None, description=NEXT_DESCRIPTION)


class JobReport(BaseModel):
    """What the pipeline measured while making the result (phase lengths, seams, foot skate, ...)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [
        {"kind": "transfer", "frames": 64, "fps": 30.0, "phases": [{"input": 9, "source": 11, "output": 11}],
         "seam": 1.1, "foot_skate": 0.02}]})
