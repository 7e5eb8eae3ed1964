# Sourced by the background launchers (resume_20k.sh, resume_final.sh): what they share.
#
# run CMD...                      runs CMD, or prints "would run: CMD" when DRY_RUN is set
# require_noodlesim PATH          exits 2 unless PATH (this checkout's noodlesim) is executable
# pin_worktree REPO WT COMMIT     makes the git worktree WT of REPO at COMMIT where WT is missing; refuses
#                                 (exit 2) a WT at another commit, so code changed later never mixes into a
#                                 long run started from COMMIT

run() { if [ -n "${DRY_RUN:-}" ]; then echo "would run: $*"; else "$@"; fi; }

require_noodlesim() {
  [ -x "$1" ] || { echo "no noodlesim at $1: run install.sh in this checkout first" >&2; exit 2; }
}

pin_worktree() {
  local repo=$1 wt=$2 commit=$3 want
  want=$(git -C "$repo" rev-parse --verify "$commit^{commit}")
  if [ ! -d "$wt" ]; then
    # a folder deleted while git still lists it as a worktree ("missing but already registered") would
    # make `worktree add` fail: prune drops only the records of worktrees whose folders are gone
    run git -C "$repo" worktree prune
    run git -C "$repo" worktree add --detach "$wt" "$want"
  elif [ "$(git -C "$wt" rev-parse HEAD)" != "$want" ]; then
    echo "$wt is at $(git -C "$wt" rev-parse --short HEAD), not at COMMIT $commit: refused" >&2
    exit 2
  fi
}
