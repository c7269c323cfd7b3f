"""Registration of multi-view stereo clouds: ICP, slider pose refinement, far-view fusion.

Thesis Sec. 5.3.1 for the vine slider scans.
"""

from phenoskel.registration.fusion import FarViewConfig, far_view_mask
from phenoskel.registration.icp import ICPConfig, ICPResult, align_icp
from phenoskel.registration.slider import (
    RegistrationStep,
    SliderRegistrationConfig,
    SliderRegistrationResult,
    register_slider,
)

__all__ = [
    "FarViewConfig",
    "ICPConfig",
    "ICPResult",
    "RegistrationStep",
    "SliderRegistrationConfig",
    "SliderRegistrationResult",
    "far_view_mask",
    "align_icp",
    "register_slider",
]
