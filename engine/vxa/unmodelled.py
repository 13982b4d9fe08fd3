"""Provides warn_unmodelled: one warning per VXA element that asks for something voxevo does not model."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from engine.errors import SceneError
from engine.numtext import parse_number
from engine.vxa.document import ReadContext

# Element paths (indices dropped) that voxevo reads or deliberately ignores without a warning.
_QUIET = {
    "Simulator/Integration/DtFrac", "Simulator/Integration/VoxevoDtRule",
    "Simulator/Integration/VoxevoDtFrac",
    "Simulator/Features/VoxevoPoissonInShear", "Simulator/Features/VoxevoRotationDamping",
    "Simulator/Features/VoxevoFriction", "Simulator/Features/VoxevoCollisionModel",
    "Simulator/Features/VoxevoBondStrain", "Simulator/Features/VoxevoBondMode",
    "Simulator/Damping", "Simulator/Collisions/SelfColEnabled",
    "Simulator/Collisions/ColSystem", "Simulator/Collisions/CollisionHorizon",
    "Simulator/Features/VolumeEffectsEnabled", "Simulator/Features/FluidDampEnabled",
    "Simulator/Features/EnforceLatticeEnabled", "Simulator/Features/PoissonKickBackEnabled",
    "Simulator/Features/MaxVoxVelLimit", "Simulator/Features/XMixRadius", "Simulator/Features/YMixRadius",
    "Simulator/Features/ZMixRadius", "Simulator/Features/MixRadius", "Simulator/Features/BlendModel",
    "Simulator/Features/PolyExp", "Simulator/SurfMesh", "Simulator/SimStop", "Simulator/RecordHistory",
    "Simulator/StopCondition/StopConditionType", "Simulator/StopCondition/StopConditionValue",
    "Simulator/StopCondition/StopConditionFormula", "Simulator/StopCondition/InitCmTime",
    "Simulator/FitnessFunction", "Simulator/EnableExpansion", "Simulator/AttachDetach/EnableCollision",
    "Simulator/AttachDetach/watchDistance", "Simulator/AttachDetach/boundingRadius",
    "Simulator/AttachDetach/SafetyGuard", "Simulator/AttachDetach/AttachCondition",
    "Environment/Boundary_Conditions", "Environment/Fixed_Regions", "Environment/Forced_Regions",
    "Environment/Gravity/GravEnabled", "Environment/Gravity/GravAcc", "Environment/Gravity/FloorEnabled",
    "Environment/Thermal", "VXC/Lattice/Lattice_Dim", "VXC/Structure", "VXC/Palette/Material/Name",
    "VXC/Palette/Material/MatType", "VXC/Palette/Material/Display", "GPU", "RawPrint",
}
_MECHANICAL_READ = ("MatModel", "Elastic_Mod", "Plastic_Mod", "Yield_Stress", "FailModel", "Fail_Stress",
                    "Fail_Strain", "Density", "Poissons_Ratio", "CTE", "MaterialTempPhase", "uStatic",
                    "uDynamic", "SSData")
_QUIET.update(f"VXC/Palette/Material/Mechanical/{t}" for t in _MECHANICAL_READ)
_QUIET.add("Environment/GrowthAmplitude")  # evosoro's size cap (_evosoro_size_cap)
# evosoro _voxcad_land_water's fluid (dialects.read_fluid)
_QUIET.update({"Environment/AggregateDragCoefficient", "Environment/FluidEnvironment"})  # read_fluid
# Values that mean "nothing to model" for elements whose neutral value is not 0.
_NEUTRAL = {"VXC/Voxel/Vox_Name": "BOX", "VXC/Palette/Material/Mechanical/isMeasured": 1.0}
_NEUTRAL.update({f"VXC/Lattice/{a}_Dim_Adj": 1.0 for a in "XYZ"})
_NEUTRAL.update({f"VXC/Voxel/{a}_Squeeze": 1.0 for a in "XYZ"})


def warn_unmodelled(ctx: ReadContext, root: ET.Element) -> None:
    """Adds one warning per element that asks for something voxevo does not model."""
    _walk(ctx, root, root.tag, "" if root.tag == "VXA" else "VXC")


def _walk(ctx: ReadContext, el: ET.Element, path: str, key: str) -> None:
    counts: dict[str, int] = {}
    for child in el:
        counts[child.tag] = counts.get(child.tag, 0) + 1
    seen: dict[str, int] = {}
    for child in el:
        seen[child.tag] = seen.get(child.tag, 0) + 1
        label = child.tag if counts[child.tag] == 1 else f"{child.tag}[{seen[child.tag]}]"
        child_path = f"{path}/{label}" if path else label
        child_key = f"{key}/{child.tag}" if key else child.tag
        if child_key == "DMF":
            child_key = "VXC"
        if child_key in _QUIET:
            continue
        if len(child):
            _walk(ctx, child, child_path, child_key)
        elif not _is_neutral(child.text, _NEUTRAL.get(child_key, 0.0)):
            ctx.warn(f"{child_path} = {(child.text or '').strip()!r}: not modelled by voxevo, ignored")


def _is_neutral(text: str | None, neutral) -> bool:
    s = (text or "").strip()
    if not s or s.lower() == "false":
        return True
    if isinstance(neutral, str):
        return s == neutral
    try:
        return parse_number(s, "") == neutral
    except SceneError:
        return False
