"""The exception hierarchy: every error ArtiSG raises on purpose derives from ArtisgError."""


def _rebuild_error(cls: type, args: tuple, state: dict) -> "ArtisgError":
    """Unpickle an ArtisgError without calling its class's own __init__ (see ArtisgError.__reduce__)."""
    exc = cls.__new__(cls)
    Exception.__init__(exc, *args)
    exc.__dict__.update(state)
    return exc


class ArtisgError(Exception):
    """Root of all ArtiSG errors. The CLI turns these into one line on stderr and exit code 2 (1 for a TaskFailedError).

    Errors pickle with their message and attributes whatever their __init__ takes, so one raised in a worker
    process (the evaluations' --workers) reaches the parent as itself: by default an exception is rebuilt as
    cls(*args), which fails for (path, problem) style constructors and breaks the whole process pool.
    """

    def __reduce__(self):
        return _rebuild_error, (type(self), self.args, dict(self.__dict__))


class TaskFailedError(ArtisgError):
    """The input was valid but the task could not be done (a scan that shows no object to build a graph of).

    The CLI prints it as ``artisg: failed: <message>`` and exits 1, like a task that ran and failed; the
    previous output stays as it was.
    """


class InputError(ArtisgError):
    """An argument, option or value given by the user is not allowed."""


class SceneError(ArtisgError):
    """A scene name, seed, MJCF file or scene sidecar is unknown or invalid."""


class MemoryFileError(ArtisgError):
    """A scene-graph memory file is missing, corrupt, of the wrong version or inconsistent.

    The message always names the file and the problem.
    """

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class GraphError(ArtisgError):
    """A scene graph violates its invariants (dangling edge, duplicate id, bad axis...)."""


class RobotModelError(ArtisgError):
    """A robot or tool model cannot be found or built."""


class EncoderUnavailableError(ArtisgError):
    """An encoder's model files or runtime packages are not installed."""


class UnknownTargetError(InputError):
    """A target phrase names nothing in the memory or scene: no node (or object) matches it well enough.

    Attributes:
        target: the phrase.
        best: the best-matching node or object (its id, or its label), or None when there was none.
        best_score: that match's cosine, or None.
        threshold: the cosine a match needs.
    """

    def __init__(self, message: str, *, target: str, best: str | None = None, best_score: float | None = None,
                 threshold: float | None = None):
        self.target = target
        self.best = best
        self.best_score = best_score
        self.threshold = threshold
        super().__init__(message)
