# Sourced by scripts/demo and scripts/test: make .venv with the pinned dependencies.
# Needs only python3 (>= 3.11) and the package index; safe to run again (it is quick then).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
py=${PYTHON:-python3}
"$py" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || {
    echo "rehab-gym needs Python >= 3.11; $py is $("$py" --version 2>&1)" >&2
    exit 2
}
if [ ! -x .venv/bin/python ]; then
    echo "setting up .venv (first run only) ..." >&2
    "$py" -m venv .venv 2>/dev/null || {
        # Debian's python3 without python3-venv: virtualenv from the package index does the same.
        "$py" -m pip install --quiet --user virtualenv
        "$py" -m virtualenv --quiet .venv
    }
fi
stamp=.venv/.installed-$(cat pyproject.toml constraints.txt | cksum | cut -d' ' -f1)
if [ ! -e "$stamp" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -c constraints.txt -e ".[test]"
    rm -f .venv/.installed-*
    touch "$stamp"
fi
