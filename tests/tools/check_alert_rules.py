"""Reads the Prometheus alerting rules in a Markdown file's ```yaml blocks (those with
`groups:`) with PyYAML and parses each rule's `expr` with promql-parser (a binding of
the Rust PromQL parser that Prometheus' own grammar is ported to).

    check_alert_rules.py FILE.md

Prints one JSON object on stdout: {alert name: [the metric names its expression
selects]}; on a YAML or PromQL error prints it on stderr and exits 1.
"""

import json
import re
import sys

import promql_parser
import yaml


def selected_metrics(node, found):
    """Every vector selector's metric name under `node`, in the order they appear."""
    name = type(node).__name__
    if name == "VectorSelector":
        found.append(node.name)
    elif name == "MatrixSelector":
        selected_metrics(node.vector_selector, found)
    elif name == "BinaryExpr":
        selected_metrics(node.lhs, found)
        selected_metrics(node.rhs, found)
    elif name == "Call":
        for arg in node.args:
            selected_metrics(arg, found)
    elif name in ("AggregateExpr", "ParenExpr", "UnaryExpr", "SubqueryExpr"):
        selected_metrics(node.expr, found)
    elif name not in ("NumberLiteral", "StringLiteral"):
        raise ValueError(f"a {name} in an expression: teach check_alert_rules.py about it")
    return found


def main(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    alerts = {}
    for block in re.findall(r"```yaml\n(.*?)```", text, re.S):
        try:
            document = yaml.safe_load(block)
        except yaml.YAMLError as e:
            print(f"{path}: not YAML: {e}", file=sys.stderr)
            return 1
        if not isinstance(document, dict) or "groups" not in document:
            continue
        for group in document["groups"]:
            for rule in group["rules"]:
                alert = rule.get("alert") or rule.get("record")
                try:
                    expr = promql_parser.parse(rule["expr"])
                except Exception as e:  # the binding raises its own error type
                    print(f"{path}: {alert}: not PromQL: {e}", file=sys.stderr)
                    return 1
                alerts[alert] = selected_metrics(expr, [])
    json.dump(alerts, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
