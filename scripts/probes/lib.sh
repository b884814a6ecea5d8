# Shared by the probes (sourced, not run). `probe_start "VARIANT …" "$@"`: with -h or
# --help prints the script's opening comment and exits 0; with an argument that is not one
# of the variants (an empty list: no argument at all) prints it to stderr and exits 2; then
# goes to the repository root.
probe_usage() { sed -n '2,/^[^#]/s/^# \{0,1\}//p' "$0"; }
probe_start() {
  local allowed=" $1 " arg=${2:-}
  case "$arg" in -h | --help) probe_usage; exit 0 ;; esac
  [[ "$allowed" == *" $arg "* ]] || { probe_usage >&2; exit 2; }
  cd "$(dirname "$0")/../.."
}
