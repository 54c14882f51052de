#!/usr/bin/env bash
# Field check: apply the Return profile, run the preflight checklist, print one verdict line.
# The verdict comes only from rtlctl's exit codes (0 ok, 1 check failed, 2 bad input,
# 3 no vehicle, 4 refused); this script's exit code is rtlctl's, so it can be chained.
#
#   examples/field-check.sh [--all] [PROFILE] [CHECKLIST]
#   RTLCTL_CONNECT=udpin://0.0.0.0:14550 examples/field-check.sh
#
# --all: every vehicle on the link gets the profile and the checklist; GO only when every
# vehicle applied it and passed (the failed steps are named per vehicle).
#
# Reports go to one folder per run (default field-reports/<UTC time>/ under the current
# directory; set RTLCTL_REPORTS=DIR to choose it): set-params.log, preflight.txt (the ✔/✘
# lines), preflight.xml (JUnit, for CI dashboards) and check.log (errors, if any).
set -u
here="$(cd "$(dirname "$0")" && pwd)"
fleet=()
if [ "${1:-}" = "--all" ]; then
  fleet=(--all)
  shift
fi
profile="${1:-$here/profiles/default.yaml}"
checklist="${2:-$here/checklists/preflight.yaml}"
rtlctl="${RTLCTL:-rtlctl}"
reports="${RTLCTL_REPORTS:-field-reports/$(date -u +%Y%m%dT%H%M%SZ)}"

if ! mkdir -p "$reports" 2>/dev/null; then
  echo "NO-GO: cannot create the report folder $reports; set RTLCTL_REPORTS to a writable folder"
  exit 2
fi
# Prove every report file writable before anything goes to the vehicle (exit 2 = nothing sent):
# a probe file created and removed in the folder, and each existing report a writable file.
probe="$(mktemp "$reports/.rtlctl-probe-XXXXXX" 2>/dev/null)" && rm -f "$probe" || probe=""
for f in set-params.log preflight.txt preflight.xml check.log; do
  if [ -z "$probe" ] || [ -d "$reports/$f" ] || { [ -e "$reports/$f" ] && [ ! -w "$reports/$f" ]; }; then
    echo "NO-GO: cannot write $reports/$f; set RTLCTL_REPORTS to a writable folder"
    exit 2
  fi
done

"$rtlctl" set-params "$profile" --yes ${fleet[@]+"${fleet[@]}"} >"$reports/set-params.log" 2>&1
rc=$?
if [ "$rc" -ne 0 ]; then
  case "$rc" in
    2) why="bad profile or option" ;;
    3) why="no vehicle on the link (check the radio, or set RTLCTL_CONNECT)" ;;
    4) why="the vehicle refused the parameters; nothing changed" ;;
    7) why="link lost while writing; run again to see what the vehicle holds" ;;
    *) why="set-params exited $rc" ;;
  esac
  echo "NO-GO: profile not applied: $why (see $reports/set-params.log)"
  exit "$rc"
fi

"$rtlctl" check "$checklist" --yes ${fleet[@]+"${fleet[@]}"} --junit "$reports/preflight.xml" \
  >"$reports/preflight.txt" 2>"$reports/check.log"
rc=$?
case "$rc" in
  0) echo "GO: profile applied and every preflight step passed (reports in $reports)" ;;
  1)
    # The names of the failed steps, from the ✘ lines, so the crew knows what to fix.
    # With --all the lines start with [ID]; the name then says which vehicle.
    failed="$(sed -n -e 's/^✘ *[0-9]*\. //p' -e 's/^\[\([0-9]*\)\] ✘ *[0-9]*\. /sysid \1 /p' \
      "$reports/preflight.txt" | sed 's/  .*//' | paste -sd, - | sed 's/,/, /g')"
    echo "NO-GO: preflight failed: ${failed:-see the report} (see $reports/preflight.txt)"
    ;;
  2) echo "NO-GO: bad checklist or option: $(head -n 1 "$reports/check.log")" ;;
  3) echo "NO-GO: no vehicle on the link (check the radio, or set RTLCTL_CONNECT)" ;;
  *) echo "NO-GO: rtlctl check exited $rc (see $reports/check.log)" ;;
esac
exit "$rc"
