"""Child process for the app-killed drill: the app on a glove at the given port, a glove
trial running, then it waits to be killed. Prints `running <trial id>` once moving.

    python -m tests.drill_app_child DB_PATH PORT WORK_DIR
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

from tests.drill_util import make_app, start_glove_trial


def main(db_path: str, port: str, work_dir: str) -> None:
    app = make_app(Path(work_dir), db_path=db_path, trial_duration_s=60.0)
    start_glove_trial(app, port)
    print(f"running {app.state.trial.trial_id}", flush=True)
    threading.Event().wait()


if __name__ == "__main__":
    main(*sys.argv[1:4])
