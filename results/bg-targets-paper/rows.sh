# Sourced by resume.sh and sync.sh: result rows (results.jsonl, one JSON row a line, each
# starting with its trial's id) merged by trial, so that neither a stale runs/ folder nor a
# stale commit loses a row.

# the lines of file $1 whose trial has no row in file $2 (all of $1 when $2 is missing)
rows_not_in() {
  [ -f "$1" ] || return 0
  if [ -f "$2" ]; then
    grep -v -F -f <(sed -n 's/^\({"trial":{"id":"[0-9a-f]*"\).*/\1/p' "$2") "$1" || true
  else
    cat "$1"
  fi
}

# whether file $1 holds a row of trial $2
has_row() {
  [ -f "$1" ] && grep -q -F "{\"trial\":{\"id\":\"$2\"" "$1"
}

# the committed rows $2 become the sweep's rows $1 and every committed row the sweep lacks
# (a runs/ folder older than the commit, or one restarted without its rows)
keep_rows() {
  [ -f "$1" ] || return 0
  cp "$1" "$2.new.$$"
  add_missing_rows "$2" "$2.new.$$"
  local kept=$(($(wc -l < "$2.new.$$") - $(wc -l < "$1")))
  [ "$kept" -eq 0 ] || echo "$1 lacks $kept committed rows; they stay in $2" >&2
  mv "$2.new.$$" "$2"
}

# appends to the sweep's rows $2 every committed row of $1 it lacks (before the sweep starts)
add_missing_rows() {
  [ -f "$1" ] || return 0
  # found and appended under the lock the sweep's writers take: a sweep of the other chain
  # may be appending, or the other chain adding the same committed rows at the same moment
  {
    flock 9
    local missing
    missing="$(rows_not_in "$1" "$2")"
    [ -z "$missing" ] || printf '%s\n' "$missing" >&9
  } 9>> "$2"
}
