"""Moved to cspr_gym.evaluation.tuning (scoring lives beside training, importing no trainer). This
name keeps working for one release, with a DeprecationWarning: it is that module itself."""

import sys
import warnings

from cspr_gym.evaluation import tuning as _moved

warnings.warn("cspr_gym.training.tuning moved to cspr_gym.evaluation.tuning; the old name goes in the next release",
              DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
