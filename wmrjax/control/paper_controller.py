"""What the paper's two controllers share: `Gains` as parameters and the outer law (15)."""

import dataclasses

from wmrjax._infra.validation import check_option
from wmrjax.control.gains import check_gains, gain_space
from wmrjax.control.kinematic_law import KINEMATIC_LAWS
from wmrjax.control.protocol import Controller
from wmrjax.params.space import ParamSpace


@dataclasses.dataclass(frozen=True, kw_only=True)
class PaperController(Controller):
    """Base of `Robust` and `FeedbackLinearization`; its parameters are `wmrjax.Gains`.

    Attributes:
        kinematic_law: where the outer law takes h, "paper" (h(ζ) of (15), singular
            on the axle line) or "point" (h(ζ_d), never singular): `wmrjax.control.kinematic_law`.
    """

    kinematic_law: str = "paper"

    def __post_init__(self):
        check_option("kinematic_law", self.kinematic_law, KINEMATIC_LAWS)

    def space(self) -> ParamSpace:
        """`wmrjax.control.gains.gain_space()`: the eight entries of `Gains`, positive,
        in `BOUNDS`."""
        return gain_space()

    def check_params(self, params) -> None:
        """`Gains`, every entry finite and > 0 (`wmrjax.control.gains.check_gains`)."""
        check_gains(params)

    @property
    def singular(self) -> bool:
        """The paper's law (15) is singular on the axle line; the point law is not."""
        return self.kinematic_law == "paper"
