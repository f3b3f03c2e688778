"""Moved to cspr_gym.evaluation.video (scoring lives beside training, importing no trainer). This
name keeps working for one release, with a DeprecationWarning: it is that module itself."""

import sys
import warnings

from cspr_gym.evaluation import video as _moved

warnings.warn("cspr_gym.training.video moved to cspr_gym.evaluation.video; the old name goes in the next release",
              DeprecationWarning, stacklevel=2)
sys.modules[__name__] = _moved
