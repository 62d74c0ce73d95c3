"""``python -m sb3_tap.collect --env Hopper-v5 --namespace mydata --sac-steps 250000`` (= ``sb3-tap collect ...``)."""

from sb3_tap.collect.cli import main

if __name__ == "__main__":
    main(prog="python -m sb3_tap.collect")  # not "__main__.py"
