# Sourced by the evaluate*.sh scripts (not run on its own): their shared setup. HERE is this
# folder (summary.py, fig7.py and the plugin fpi.py); the scripts run in the pilot's data folder,
# results/kickstart/pilots/fitted_critic. `fpi` runs uav-marl on the pilot's own models/ (not
# committed: `fitted.py fit ... --merge` writes them again).
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
cd "$HERE/../../../../results/kickstart/pilots/fitted_critic"
export PYTHONPATH=$HERE UAV_MARL_PLUGINS=fpi
fpi() { UAV_MARL_MODELS=$PWD/models uav-marl "$@"; }
modes="--action-modes sample spread"
