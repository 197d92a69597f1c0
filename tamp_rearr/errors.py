"""One exception type per area, so callers can catch what concerns them and
people read what was wrong, where, and what would be accepted."""


class TampRearrError(Exception):
    """Base of every error this project raises on purpose."""


class ScenarioError(TampRearrError):
    """A scenario YAML is missing, malformed or asks for something impossible."""


class AssetError(TampRearrError):
    """A robot or object model file is missing, unreadable or unusable."""


class EpisodeError(TampRearrError):
    """An episode could not be generated within its sampling budget."""


class TrainingError(TampRearrError):
    """A training run cannot go on as asked (a checkpoint of another run in its way)."""
