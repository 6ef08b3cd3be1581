//! The testkit's own checks: a helper that cannot fail proves nothing.

mod stats {
    use vibrobot_tests::stats::*;

    #[test]
    fn percentiles_take_the_nearest_rank() {
        let sorted = [10u64, 20, 30, 40, 50];
        assert_eq!(percentile(&sorted, 0.0), Some(10));
        assert_eq!(percentile(&sorted, 0.5), Some(30));
        assert_eq!(percentile(&sorted, 0.99), Some(50));
        assert_eq!(percentile::<u64>(&[], 0.5), None);
        assert_eq!(percentile_us(&[1500], 0.5), 1.5);
        assert!(percentile_us(&[], 0.5).is_nan());
    }

    #[test]
    fn the_scheduling_policy_is_read_past_a_name_with_spaces_and_parentheses() {
        // stat(5) fields 3–40 as placeholders, then the policy (41), then more.
        let fields: Vec<String> = (3..=40).map(|f| f.to_string()).collect();
        let stat = format!("42 (control (pool) 0) {} 1 0 0", fields.join(" "));
        assert_eq!(scheduling_policy(&stat), Some(1));
        assert_eq!(scheduling_policy("42 (short) R 1"), None);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn this_process_has_memory_and_cpu() {
        assert!(memory_mib("self", "VmRSS:").is_some_and(|m| m > 0.0));
        assert!(cpu_s("self").is_some_and(|s| s >= 0.0));
    }
}

mod schema {
    use serde_json::json;
    use vibrobot_tests::foxglove::check_schema;

    #[test]
    fn the_schema_check_can_fail() {
        let schema = json!({
            "type": "object",
            "required": ["a"],
            "properties": { "a": { "type": "integer", "minimum": 0 }, "m": { "$ref": "#/$defs/M" } },
            "$defs": { "M": { "type": "string", "enum": ["x", "y"] } }
        });
        assert!(check_schema(&schema, &json!({"a": 1, "m": "x"})).is_ok());
        assert!(check_schema(&schema, &json!({"m": "x"})).is_err());
        assert!(check_schema(&schema, &json!({"a": -1})).is_err());
        assert!(check_schema(&schema, &json!({"a": 1.5})).is_err());
        assert!(check_schema(&schema, &json!({"a": 1, "m": "z"})).is_err());
    }
}
