"""Writes the vehicle files of session 35's one-group-at-a-time table (docs/learning.md).

    python docs/probes/test_range_vehicles.py OUT_DIR

OUT_DIR/test-ranges-GROUP.toml is configs/vehicles/hexacopter.toml with [params.test] set to
the train ranges and one group widened to its test range. GROUP is mass, inertia, drag, arm,
fext (f_ext) or text (tau_ext); `none` widens nothing and `all` keeps the hexacopter's own test
ranges. Fly them with `sama eval --run runs/s30-default --vehicle OUT_DIR/test-ranges-GROUP.toml
--scenario test ...`. Needs: Python 3 alone.
"""
import pathlib
import sys

GROUPS = {
    "none": [], "mass": ["mass"], "inertia": ["jx", "jy", "jz"], "drag": ["cdv", "cdw"],
    "arm": ["arm"], "fext": ["fext_x", "fext_y", "fext_z"], "text": ["text_x", "text_y", "text_z"],
}


def entries(text):
    """key -> value text of a [params.*] table (comments dropped), in file order."""
    out = {}
    for line in text.strip().splitlines():
        line = line.split("#")[0].strip()
        if line:
            key, value = line.split("=", 1)
            out[key.strip()] = value.strip()
    return out


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    out = pathlib.Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    src = (pathlib.Path(__file__).parents[2] / "configs/vehicles/hexacopter.toml").read_text()
    head, rest = src.split("[params.train]")
    train_text, test_text = rest.split("[params.test]")
    train, test = entries(train_text), entries(test_text)
    for group, keys in {**GROUPS, "all": list(train)}.items():
        widened = {k: test[k] if k in keys else v for k, v in train.items()}
        table = lambda d: "".join(f"{k} = {v}\n" for k, v in d.items())  # noqa: E731
        text = f"{head}[params.train]\n{table(train)}\n[params.test]\n{table(widened)}"
        (out / f"test-ranges-{group}.toml").write_text(text)


if __name__ == "__main__":
    main()
