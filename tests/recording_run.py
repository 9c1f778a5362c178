"""A stand-in for :class:`shoepose.tracking.StageRun` that the training tests share."""


class RecordingRun:
    """Stands in for StageRun; raises KeyboardInterrupt once ``stop_after`` steps are logged."""

    def __init__(self, stop_after: int | None = None) -> None:
        self.metrics: list[tuple[int, dict[str, float]]] = []
        self.params: dict = {}
        self.stop_after = stop_after

    def log_params(self, params: dict) -> None:
        self.params |= params

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        self.metrics.append((step, dict(metrics)))
        if self.stop_after is not None and step >= self.stop_after:
            raise KeyboardInterrupt
