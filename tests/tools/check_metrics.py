"""Parses an OpenMetrics exposition with the parser of Prometheus' own Python client
(`prometheus_client.openmetrics.parser`, strict: types, suffixes, label syntax, # EOF).

    check_metrics.py FILE

Prints one JSON object on stdout: {"families": {name: {"type": t, "samples": {sample
name with its labels as name{k="v",...}: value}}}}; on a parse error prints it on
stderr and exits 1.
"""

import json
import math
import sys

from prometheus_client.openmetrics.parser import text_string_to_metric_families


def sample_key(sample):
    if not sample.labels:
        return sample.name
    # In the order the exposition wrote them, as the text spells a sample.
    labels = ",".join(f'{k}="{v}"' for k, v in sample.labels.items())
    return f"{sample.name}{{{labels}}}"


def main(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    families = {}
    try:
        for family in text_string_to_metric_families(text):
            samples = {}
            for sample in family.samples:
                value = sample.value
                samples[sample_key(sample)] = value if math.isfinite(value) else str(value)
            families[family.name] = {"type": family.type, "samples": samples}
    except ValueError as e:
        print(f"not OpenMetrics: {e}", file=sys.stderr)
        return 1
    print(json.dumps({"families": families}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
