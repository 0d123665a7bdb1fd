#!/usr/bin/env bash
# Print the path of a Python >= 3.12 that really runs (mrcal ships wheels only for >= 3.12).
# pyenv shims on PATH exist for versions that are not selected and fail when run, so every
# candidate is executed, not just looked up.
set -u
candidates=(python3.13 python3.12)
if command -v pyenv >/dev/null 2>&1; then
  root=$(pyenv root 2>/dev/null)
  for p in "$root"/versions/3.1[2-9]*/bin/python3.1[2-9] "$root"/versions/3.[2-9]*/bin/python3; do
    [ -x "$p" ] && candidates+=("$p")
  done
fi
candidates+=(/usr/bin/python3.13 /usr/bin/python3.12 python3)
for c in "${candidates[@]}"; do
  if out=$("$c" -c 'import sys; assert sys.version_info >= (3, 12); print(sys.executable)' 2>/dev/null); then
    echo "$out"; exit 0
  fi
done
echo "find_python: no Python >= 3.12 found (tried: ${candidates[*]}); install one, e.g. 'pyenv install 3.12'" >&2
exit 1
