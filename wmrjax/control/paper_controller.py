"""What the paper's two controllers share: `Gains` as parameters and the outer law (15)."""

import dataclasses

from wmrjax.control.gains import check_gains, gain_space
from wmrjax.control.kinematic_law import KinematicLaw, TargetLaw
from wmrjax.control.protocol import Controller
from wmrjax.params.space import ParamSpace


@dataclasses.dataclass(frozen=True, kw_only=True)
class PaperController(Controller):
    """Base of `Robust` and `FeedbackLinearization`; its parameters are `wmrjax.Gains`.

    Attributes:
        kinematic_law: where the outer law takes h, a `wmrjax.control.kinematic_law.KinematicLaw`:
            `TargetLaw()` ("paper": h(ζ) of (15), singular on the axle line) or
            `LookAheadLaw()` ("point": h(ζ_d), never singular). A name becomes its object.
    """

    kinematic_law: KinematicLaw = TargetLaw()

    def __post_init__(self):
        object.__setattr__(self, "kinematic_law", KinematicLaw.of(self.kinematic_law))

    def space(self) -> ParamSpace:
        """`wmrjax.control.gains.gain_space()`: the eight entries of `Gains`, positive,
        in `BOUNDS`."""
        return gain_space()

    def check_params(self, params) -> None:
        """`Gains`, every entry finite and > 0 (`wmrjax.control.gains.check_gains`)."""
        check_gains(params)

    @property
    def singular(self) -> bool:
        """Whether the kinematic law's h is singular on the axle line (`KinematicLaw.singular`)."""
        return self.kinematic_law.singular
