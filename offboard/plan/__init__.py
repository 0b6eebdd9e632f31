"""Flight plans (pure): the model, the TOML and QGroundControl loaders, the pre-flight feasibility check and the
segment sequencer the flight's control loop steps. See docs/plans.md."""

from offboard.plan.build import BuiltSegment, build_segment
from offboard.plan.errors import PlanError
from offboard.plan.feasibility import PlanCheck, SegmentCheck, check_plan
from offboard.plan.load import load_plan
from offboard.plan.model import GeoPoint, Plan, Segment
from offboard.plan.qgc import parse_qgc
from offboard.plan.sequencer import SegmentEvent, Sequencer, SequencerOutput, plan_origin
from offboard.plan.toml_loader import parse_toml

__all__ = [
    "BuiltSegment",
    "GeoPoint",
    "Plan",
    "PlanCheck",
    "PlanError",
    "Segment",
    "SegmentCheck",
    "SegmentEvent",
    "Sequencer",
    "SequencerOutput",
    "build_segment",
    "check_plan",
    "load_plan",
    "parse_qgc",
    "parse_toml",
    "plan_origin",
]
