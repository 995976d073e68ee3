"""The exception hierarchy: every error ArtiSG raises on purpose derives from ArtisgError."""


class ArtisgError(Exception):
    """Root of all ArtiSG errors. The CLI turns these into one line on stderr and exit code 2."""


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
