"""Moved to cspr_gym.evaluation.robustness (scoring lives beside training, importing no trainer). This
name keeps working for one release, with a DeprecationWarning: it is that module itself."""

import sys
import warnings

from cspr_gym.evaluation import robustness as _moved

warnings.warn("cspr_gym.training.robustness moved to cspr_gym.evaluation.robustness; the old name goes in the next "
              "release", DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
