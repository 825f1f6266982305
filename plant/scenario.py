"""The plant's part of a scenario as plain data: initial state, disturbance, vehicle, RK4 step.

JSON form: `{"initial": {"x": .., "y": .., ..., "r": ..}, "disturbance": {"profile": "sine",
"mean": 1, "amplitude": 0.1, "omega": 0.2} | {"profile": "step", "t_start": 0, "t_end": 60} |
{"profile": "none"}, "disturbance_scale": 1.0, "rk4_step": 0.01, "vehicle": {Table 7 overrides},
"environment": {"kind": "paper"} | {"kind": "calm"} | {"kind": "current", "mean": [N, E, D], "sigma": 0.05,
"tau": 60, "seed": 1}}`. Without "environment" the water is "paper": the "disturbance" profile above; "calm"
and "current" replace it (`plant.environment`, docs/environment.md).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from autopilot.kernel.vehicle import TABLE7, VehicleParams
from link.wire import VehicleState
from plant.disturbance import NoProfile, Profile, SineProfile, StepProfile
from plant.environment import PAPER, Environment, PaperEnvironment, environment_from_dict, environment_to_dict
from plant.plant import Plant

_PROFILES: dict[str, type] = {"sine": SineProfile, "step": StepProfile, "none": NoProfile}


@dataclass(frozen=True)
class PlantSetup:
    initial: VehicleState
    profile: Profile = field(default_factory=NoProfile)
    disturbance_scale: float = 1.0
    rk4_step: float = 0.01
    vehicle: VehicleParams = TABLE7
    environment: Environment = PAPER

    def build(self) -> Plant:
        return Plant(self.initial, self.vehicle, self.profile, self.rk4_step,
                     disturbance_scale=self.disturbance_scale, environment=self.environment)

    def to_dict(self) -> dict[str, Any]:
        name = next(k for k, v in _PROFILES.items() if isinstance(self.profile, v))
        data = {"initial": self.initial._asdict(), "disturbance": {"profile": name, **asdict(self.profile)},
                "disturbance_scale": self.disturbance_scale, "rk4_step": self.rk4_step,
                "vehicle": self.vehicle._asdict()}
        if not isinstance(self.environment, PaperEnvironment):
            data["environment"] = environment_to_dict(self.environment)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlantSetup:
        """ValueError naming the missing or bad entry."""
        if not isinstance(data, dict):
            raise ValueError(f"must be an object (initial, disturbance, ...), got {data!r}")
        try:
            initial = data["initial"]
            missing = [f for f in VehicleState._fields if f not in initial]
            if missing:
                raise ValueError(f"initial state lacks {missing}")
            state = VehicleState(*(float(initial[f]) for f in VehicleState._fields))
            dist = dict(data.get("disturbance", {"profile": "none"}))
            kind = dist.pop("profile", "none")
            if kind not in _PROFILES:
                raise ValueError(f"disturbance profile must be one of {sorted(_PROFILES)}, got {kind!r}")
            profile = _PROFILES[kind](**{k: float(v) for k, v in dist.items()})
            known = set(VehicleParams._fields)
            overrides = data.get("vehicle", {})
            unknown = set(overrides) - known
            if unknown:
                raise ValueError(f"unknown vehicle parameters {sorted(unknown)}")
            vehicle = VehicleParams(**{k: float(v) for k, v in overrides.items()})
            return cls(state, profile, float(data.get("disturbance_scale", 1.0)),
                       float(data.get("rk4_step", 0.01)), vehicle, environment_from_dict(data.get("environment")))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"plant scenario: {exc!r}") from exc
