#!/usr/bin/env python3
"""Generates malformed specs for the hostile-input test (issue 9, docs/stability.md).

Every spec is a mutation of a valid spec from jobs/ that is invalid by construction, and the
manifest says which JSON Pointer the error must name. Usage:
    generate.py SOURCE_DIR OUT_DIR [COUNT] [SEED]
writes OUT_DIR/NNNN.json and OUT_DIR/manifest.tsv (file, expected pointer, mutation).
"""
import copy
import json
import os
import random
import sys

BASES = [
    "jobs/bar1d/case_a.json", "jobs/bar1d/case_b.json", "jobs/bar1d/case_e.json",
    "jobs/plate2d/case_I.json", "jobs/plate2d/case_II.json",
    "jobs/three_point_bending/coarse.json",
]


def esc(token):
    return str(token).replace("~", "~0").replace("/", "~1")


def pointer(path):
    return "".join("/" + esc(p) for p in path)


def leaves(doc, path=()):
    """(path, value) of every number, string and bool below doc."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from leaves(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from leaves(v, path + (i,))
    else:
        yield path, doc


def get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def put(doc, path, value):
    get(doc, path[:-1])[path[-1]] = value


def deep(depth, leaf=1):
    text = "[" * depth + json.dumps(leaf) + "]" * depth
    return text


# Keys whose value only the schema constrains by type (any other string is fine): skip for
# "wrong string" mutations. Names and descriptions take any string.
FREE_STRINGS = {"name", "description", "comment"}
# Numbers that any value of the right type would be valid for (so a type change is the only error).
BROKEN_EXPRESSIONS = ["x +* 2", "sin(", "a*", "x ? 1", "((((x)", "x $ 2", "nosuchvar*x", "x <> 1", "1e", ")(",
                      "x" + "+x" * 20000 + ")", "(" * 5000 + "x", "x ? y ? ", "\u00e9*x", "x\u0000y"]


def mutate(base, rng):
    """Returns (text, expected_pointer, mutation)."""
    doc = copy.deepcopy(base)
    scene = doc["scene"]
    kind = rng.randrange(16)
    lv = [(p, v) for p, v in leaves(doc) if p and p[0] not in FREE_STRINGS]
    if kind == 0:  # wrong type at a leaf
        p, v = rng.choice(lv)
        if p[0] == "displacement" and p[1] == "params":
            bad = rng.choice(["abc", True, None, [], {}])
        elif isinstance(v, bool):
            bad = rng.choice([1, "yes", None, []])
        elif isinstance(v, (int, float)):
            bad = rng.choice(["1", "abc", True, None, [], {}, [1, 2]])
        elif p == ("pd_model", "gamma"):  # a positive number is a valid gamma
            bad = rng.choice([True, None, [], {}, "Auto"])
        else:
            bad = rng.choice([1, 2.5, True, None, [], {}])
        put(doc, p, bad)
        return json.dumps(doc), pointer(p), "wrong type"
    if kind == 1:  # missing required key
        choices = [("scene",), ("grid",), ("material",), ("grid", "dx"), ("material", "E")]
        if "displacement" in doc:
            choices += [("displacement", "u")]
        if "pd_region" in doc:
            choices += [("pd_region", "min"), ("pd_region", "max")]
        p = rng.choice(choices)
        del get(doc, p[:-1])[p[-1]]
        return json.dumps(doc), pointer(p), "missing key"
    if kind == 2:  # out-of-range numbers
        options = [(("grid", "dx"), rng.choice([0, -1, -1e-300])), (("material", "E"), rng.choice([0, -5, -1e300])),
                   (("material", "nu"), rng.choice([0.5, 0.7, -1.5, 12])), (("grid", "dx"), 1e300)]
        if "m" in doc:
            options.append((("m",), rng.choice([0.5, 0, -3, 1e-9])))
        if "horizon" in doc:
            options.append((("horizon",), rng.choice([0, -1])))
        if scene == "three_point_bending":
            options.append((("loading", "steps"), rng.choice([0, -1])))
            options.append((("fracture", "break_tolerance"), rng.choice([1, 2, -0.1])))
        p, v = rng.choice(options)
        put(doc, p, v)
        return json.dumps(doc), pointer(p), "out of range"
    if kind == 3:  # numbers that overflow to inf when parsed
        p, v = rng.choice([(p, v) for p, v in lv if isinstance(v, (int, float)) and not isinstance(v, bool)])
        token = rng.choice(["1e999", "-1e999", "1E+400"])
        marker = "\"__HUGE__\""
        put(doc, p, "__HUGE__")
        return json.dumps(doc).replace(marker, token), pointer(p), "inf literal"
    if kind == 4:  # not-a-number spellings (strings or bare words)
        p, v = rng.choice([(p, v) for p, v in lv if isinstance(v, (int, float)) and not isinstance(v, bool)])
        if rng.random() < 0.5:
            put(doc, p, rng.choice(["NaN", "Infinity", "-Infinity", "nan", "1e999"]))
            return json.dumps(doc), pointer(p), "NaN string"
        put(doc, p, "__NAN__")
        return json.dumps(doc).replace("\"__NAN__\"", rng.choice(["NaN", "Infinity", "-Infinity", "nan"])), "", "bare NaN"
    if kind == 5:  # unknown key (unicode, pointer escapes)
        name = rng.choice(["gr\u00efd\u2713", "a/b~c", "\u2603", "\U0001F600key", "sc\u0065\u0301ne", "~", "/", "dX"])
        where = rng.choice([(), ("grid",), ("material",)])
        get(doc, where)[name] = rng.choice([1, "x", None])
        return json.dumps(doc, ensure_ascii=rng.random() < 0.5), pointer(where + (name,)), "unknown key"
    if kind == 6:  # unicode scene names
        doc["scene"] = rng.choice(["b\u00e4r1d", "bar1d\u2603", "\u0000", "BAR1D", "bar1d ", "plate2d\u200b", ""])
        return json.dumps(doc, ensure_ascii=rng.random() < 0.5), "/scene", "bad scene"
    if kind == 7:  # deep nesting under a known key
        p = rng.choice([("material", "E"), ("grid", "dx"), ("grid",)])
        put(doc, p, "__DEEP__")
        depth = rng.choice([100, 1000, 10000, 100000])
        return json.dumps(doc).replace("\"__DEEP__\"", deep(depth)), pointer(p), "deep nesting %d" % depth
    if kind == 8:  # deep nesting under an unknown key
        depth = rng.choice([1000, 100000])
        doc["zz_extra"] = "__DEEP__"
        return json.dumps(doc).replace("\"__DEEP__\"", deep(depth)), "/zz_extra", "deep unknown %d" % depth
    if kind == 9 and "displacement" in doc:  # broken expressions
        k = rng.randrange(len(doc["displacement"]["u"]))
        doc["displacement"]["u"][k] = rng.choice(BROKEN_EXPRESSIONS)
        return json.dumps(doc), "/displacement/u/%d" % k, "broken expression"
    if kind == 10:  # truncated / garbled JSON text
        text = json.dumps(doc)
        cut = rng.randrange(1, len(text) - 1)
        return rng.choice([text[:cut], text[:cut] + "\u00ff\ufffd", text + "}", text.replace(":", "=", 1)]), "", "syntax"
    if kind == 11:  # not an object
        return rng.choice(["[]", "42", "\"bar1d\"", "null", "true", "[" + json.dumps(doc) + "]"]), "", "not an object"
    if kind == 12:  # horizon and m both, or neither
        if "m" in doc:
            doc["horizon"] = 1.0
            return json.dumps(doc), "/m", "horizon and m"
        doc["m"] = 3
        return json.dumps(doc), "/m", "horizon and m"
    if kind == 13 and "pd_region" in doc:  # PD region outside, too short, wrong length, inverted
        dim = len(doc["pd_region"]["min"])
        choice = rng.randrange(3)
        if choice == 0:
            doc["pd_region"]["max"] = [1e6] * dim
            return json.dumps(doc), "/pd_region/max/0", "pd outside"
        if choice == 1:
            doc["pd_region"]["min"] = doc["pd_region"]["min"] + [1.0]
            return json.dumps(doc), "/pd_region/min", "pd wrong length"
        doc["pd_region"]["min"] = [-1e6] * dim
        return json.dumps(doc), "/pd_region/min/0", "pd outside"
    if kind == 14:  # huge arrays where a short one is expected
        if "size" in doc["grid"]:
            doc["grid"]["size"] = [1.0] * rng.choice([4, 1000, 100000])
            return json.dumps(doc), "/grid/size", "long array"
        doc["grid"]["length"] = [1.0] * 1000
        return json.dumps(doc), "/grid/length", "array for number"
    # kind 15 (and fall-through): a denormal dx (coordinates would collide, or dx > size) or a
    # huge domain: a spec error, not a run.
    doc["grid"]["dx"] = rng.choice([5e-324, 1e-310, 1e-200])
    return json.dumps(doc), "/grid/dx", "tiny dx"


def main():
    src, out = sys.argv[1], sys.argv[2]
    count = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
    rng = random.Random(int(sys.argv[4]) if len(sys.argv) > 4 else 9)
    bases = [json.load(open(os.path.join(src, b))) for b in BASES]
    for b in bases:
        b.pop("heavy", None)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "manifest.tsv"), "w", encoding="utf-8") as manifest:
        for i in range(count):
            text, ptr, what = mutate(rng.choice(bases), rng)
            name = "%04d.json" % i
            with open(os.path.join(out, name), "w", encoding="utf-8", errors="surrogatepass") as f:
                f.write(text)
            manifest.write("%s\t%s\t%s\n" % (name, json.dumps(ptr), what))


if __name__ == "__main__":
    main()
