#!/usr/bin/env bash
# Field check: apply the Return profile, run the preflight checklist, print one verdict line.
# Relies only on rtlctl's exit codes (0 ok, 1 check failed, 2 bad input, 3 no vehicle, 4 refused).
#
#   examples/field-check.sh [PROFILE] [CHECKLIST]
#   RTLCTL_CONNECT=udpin://0.0.0.0:14550 examples/field-check.sh
#
# Reports are written next to the working directory: preflight.json and preflight.xml (JUnit).
set -u
here="$(cd "$(dirname "$0")" && pwd)"
profile="${1:-$here/profiles/default.yaml}"
checklist="${2:-$here/checklists/preflight.yaml}"
rtlctl="${RTLCTL:-rtlctl}"

"$rtlctl" set-params "$profile" --yes >set-params.log 2>&1
rc=$?
if [ "$rc" -ne 0 ]; then
  case "$rc" in
    2) why="bad profile or option (see set-params.log)" ;;
    3) why="no vehicle on the link" ;;
    4) why="the vehicle refused the parameters; nothing changed" ;;
    *) why="set-params exited $rc (see set-params.log)" ;;
  esac
  echo "NO-GO: profile not applied: $why"
  exit "$rc"
fi

"$rtlctl" check "$checklist" --yes --json --junit preflight.xml >preflight.json 2>check.log
rc=$?
case "$rc" in
  0) echo "GO: profile applied and every preflight step passed" ;;
  1) echo "NO-GO: a preflight step failed (see preflight.json / preflight.xml)" ;;
  2) echo "NO-GO: bad checklist (see check.log)" ;;
  3) echo "NO-GO: no vehicle on the link" ;;
  *) echo "NO-GO: rtlctl check exited $rc (see check.log)" ;;
esac
exit "$rc"
