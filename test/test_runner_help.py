"""rukf-closed-loop --help states the defaults the run really uses: the estimator and horizon of the
estimator's config file (the runner passes neither unless told), never a name written into the text."""
import re
from pathlib import Path

import yaml

from rukf_ros.runner import closed_loop

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'rukf_estimator.yaml'


def test_help_names_the_configured_estimator_and_horizon_as_defaults():
    config = yaml.safe_load(CONFIG.read_text())['rukf_estimator']['ros__parameters']
    text = ' '.join(closed_loop.build_parser().format_help().split())
    estimator = re.search(r'--estimator \{[^}]*\} filter \(default: ([^)]*)\)', text)
    horizon = re.search(r'--horizon HORIZON window horizon h \(default: ([^)]*)\)', text)
    assert estimator and horizon, text
    assert estimator.group(1).split()[-1] == config['estimator'], estimator.group(0)
    assert horizon.group(1).split()[-1] == str(config['horizon']), horizon.group(0)
    # Wherever the text calls something the default estimator, it is the configured one.
    others = {'rukf': 'RUKF', 'irukf': 'iterated', 'ukf': 'UKF'}
    del others[config['estimator']]
    for line in closed_loop.build_parser().format_help().splitlines():
        if 'lock-step' in line and 'simulated time' in line:       # the description's default run
            assert not any(re.search(rf'\b{word}\b', line) for word in others.values()), line
