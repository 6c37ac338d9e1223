#!/usr/bin/env bash
# Print a command that runs a working Python 3.12, or fail with a hint.
# Order: python3.12 on PATH, pyenv's 3.12.x through PYENV_VERSION, pyenv prefix.
set -u
try() { "$@" -c 'import sys; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1; }
if try python3.12; then echo "python3.12"; exit 0; fi
if command -v pyenv >/dev/null 2>&1; then
  for v in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.12(\.|$)' | sort -rV); do
    if try env PYENV_VERSION="$v" python3.12; then echo "env PYENV_VERSION=$v python3.12"; exit 0; fi
    p="$(pyenv prefix "$v" 2>/dev/null)/bin/python3.12"
    if try "$p"; then echo "$p"; exit 0; fi
  done
fi
for p in /usr/bin/python3.12 /usr/local/bin/python3.12 "$HOME"/.pyenv/versions/3.12*/bin/python3.12; do
  if [ -x "$p" ] && try "$p"; then echo "$p"; exit 0; fi
done
echo "error: no working Python 3.12 found; install one (e.g. 'pyenv install 3.12') and retry" >&2
exit 1
