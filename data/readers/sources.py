"""Where the public data sets come from, and the error a user without them gets.

Why one module: the README, the readers' "no data here" errors and the extraction's
provenance all name the same upstream repository, commit and citation; a second
copy would drift. The project never ships the data (no licence, or the authors ask
for a citation): a user clones the upstream repository and passes its data folder as
it is, with ``--root`` or the reader's environment variable.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class DataSource:
    """One public data set: its GitHub repository, the commit checked, the folder to pass."""

    name: str
    repository: str  # owner/name on GitHub
    commit: str  # the commit the readers were checked against
    folder: str  # the repository's folder that --root takes as it is
    citation: str  # what the authors ask users to cite
    env_var: str

    @property
    def url(self) -> str:
        return f"https://github.com/{self.repository}"

    def missing_message(self, where: Path, given: bool, expected: str) -> str:
        """The error for a folder without the data; ``given``: named by --root / the env var."""
        how = ("the folder given" if given else
               f"the default folder (${self.env_var} is not set; the default is ../shared/data next "
               "to a source checkout, which an installed package does not have)")
        return (f"{where}: no {self.name} data here (expected {expected}); this is {how}. "
                f"Get the data from {self.url} (checked at commit {self.commit}), e.g. "
                f"`git clone {self.url}.git`, and pass its `{self.folder}` folder as it is: "
                f"--root CLONE/{self.folder} or {self.env_var}=CLONE/{self.folder}. "
                f"Please cite {self.citation}")


DUT = DataSource(
    name="DUT", repository="dongfang-steven-yang/vci-dataset-dut",
    commit="80b8c746833664cd1e5244fccad79c7f2a7cbe31", folder="data/",
    citation='D. Yang et al., "Top-view Trajectories: A Pedestrian Dataset of Vehicle-Crowd '
             'Interaction from Controlled Experiments and Crowded Campus", IEEE IV 2019, arXiv:1902.00487.',
    env_var="PEDMUJOCO_DUT")

CQUT = DataSource(
    name="CQUT-PVI",
    repository="Yinan-x-Zhang/CQUT-PVI-Pedestrian-Vehicle-interaction-dataset-under-right-turn-"
               "unsignalized-intersections",
    commit="d9611a074eb7f766f46fa650c25ee7d9ebce0cdb", folder="CQUT-PVI/",
    citation='Y. Zhang et al., "A Pedestrian Trajectory Prediction Model for Right-Turn Unsignalized '
             'Intersections Based on Game Theory", IEEE Transactions on Intelligent Transportation '
             'Systems, 2024, doi:10.1109/TITS.2024.3398648 (MIT licence).',
    env_var="PEDMUJOCO_CQUT")
