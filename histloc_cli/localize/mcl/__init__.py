"""Monte Carlo localization (AMCL-style) as a second method of the localize stage.

``histloc localize RUN.mcap -o LOC.mcap --method mcl [--config mcl.yaml]`` calls :func:`localize_mcl`;
the record it returns has the same topics as the histogram method (``/localization/pose`` with
covariance, ``/localization/hypotheses`` as the particle clusters, ``/diagnostics``) and
``metadata["method"] == "mcl"``. Parameters: :mod:`.config`; the loop: :mod:`.filter`.
"""

from histloc_cli.localize.mcl.config import MclConfig, load_mcl_config, parse_mcl_config
from histloc_cli.localize.mcl.filter import localize_mcl, localize_mcl_inputs

__all__ = ["MclConfig", "load_mcl_config", "localize_mcl", "localize_mcl_inputs", "parse_mcl_config"]
