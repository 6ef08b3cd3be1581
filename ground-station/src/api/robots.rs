//! `/robots` routes: the fleet, one robot, its events, and commands answered after the
//! robot's ack.

use super::error::{query_params, quoted_in_part, ApiError};
use super::AppState;
use crate::archive::{unix_ns, CommandRecord};
use crate::fleet::RobotView;
use crate::http_server::Connection;
use crate::link::CommandError;
use crate::metrics::CommandOutcome;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{ConnectInfo, MatchedPath, Path, State};
use axum::http::{Method, StatusCode, Uri};
use axum::Extension;
use axum::Json;
use proto::{AckResult, CommandKind, Direction, Event};
use serde::Serialize;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Instant;

/// The answer to a command.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[schema(example = json!({"command_id": 7, "result": "accepted"}))]
pub struct AckView {
    pub command_id: u64,
    pub result: AckResult,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// A rejection's reason as a code, for programs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refusal: Option<proto::Refusal>,
}

/// What `POST /robots/{id}/command` takes.
// Read by `parse_drive`, which tells a 400 from a 422 as serde alone would not.
#[derive(Debug, utoipa::ToSchema)]
#[schema(example = json!({"direction": "forward", "speed": 0.5, "until": {"distance_m": 1.5}}))]
// For the schema only (`additionalProperties: false`): `parse_drive` refuses other keys.
#[serde(deny_unknown_fields)]
pub struct DriveBody {
    pub direction: DriveDirection,
    /// 0 to 1 of the robot's best speed; 0 stops.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub speed: f64,
    /// Where the robot stops by itself: `{"distance_m": D}` (ground travelled, 0 < D ≤
    /// 10000) or `{"duration_s": T}` (0 < T ≤ 86400).
    #[schema(schema_with = until_schema)]
    pub until: Option<proto::Goal>,
}

/// `until` as `parse_until` takes it: an object of one key, in range, nothing else
/// (the derived schema of `proto::Goal` would allow other keys beside it).
fn until_schema() -> utoipa::openapi::Schema {
    use utoipa::openapi::schema::{AdditionalProperties, ObjectBuilder, OneOfBuilder, Type};
    let goal = |key: &str, max: f64, what: &str| {
        let number = ObjectBuilder::new()
            .schema_type(Type::Number)
            .exclusive_minimum(Some(0.0))
            .maximum(Some(max))
            .description(Some(what));
        ObjectBuilder::new()
            .schema_type(Type::Object)
            .property(key, number)
            .required(key)
            .additional_properties(Some(AdditionalProperties::FreeForm(false)))
    };
    OneOfBuilder::new()
        .item(goal(
            "distance_m",
            proto::Goal::MAX_DISTANCE_M,
            "ground travelled (the idler's), m",
        ))
        .item(goal(
            "duration_s",
            proto::Goal::MAX_DURATION_S,
            "time driving, s",
        ))
        .into()
}

/// Which way a command drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, utoipa::ToSchema)]
#[schema(rename_all = "snake_case")]
pub enum DriveDirection {
    Forward,
    Reverse,
}

impl From<DriveBody> for CommandKind {
    fn from(body: DriveBody) -> CommandKind {
        let direction = match body.direction {
            DriveDirection::Forward => Direction::Forward,
            DriveDirection::Reverse => Direction::Reverse,
        };
        match body.until {
            None => CommandKind::Drive {
                direction,
                speed: body.speed,
            },
            Some(until) => CommandKind::DriveUntil {
                direction,
                speed: body.speed,
                until,
            },
        }
    }
}

/// `{"distance_m": D}` or `{"duration_s": T}`; missing or mistyped is 400, out of
/// range 422 (the robot checks again).
fn parse_until(value: &serde_json::Value) -> Result<proto::Goal, ApiError> {
    let object = value.as_object().filter(|o| o.len() == 1).ok_or_else(|| {
        ApiError::malformed("\"until\" must be {\"distance_m\": D} or {\"duration_s\": T}")
    })?;
    let (key, number) = object
        .iter()
        .next()
        .ok_or_else(|| ApiError::malformed("\"until\" is empty"))?;
    let number = number
        .as_f64()
        .ok_or_else(|| ApiError::malformed(format!("\"until.{key}\" must be a number")))?;
    let (goal, max) = match key.as_str() {
        "distance_m" => (proto::Goal::DistanceM(number), proto::Goal::MAX_DISTANCE_M),
        "duration_s" => (proto::Goal::DurationS(number), proto::Goal::MAX_DURATION_S),
        other => {
            return Err(ApiError::malformed(format!(
                "\"until\" takes distance_m or duration_s, not {other:?}"
            )))
        }
    };
    if !(number > 0.0 && number <= max) {
        return Err(ApiError::out_of_range(
            &format!("until.{key}"),
            format!("must be above 0 and at most {max}, got {number:?}"),
        ));
    }
    Ok(goal)
}

/// `GET /robots`'s filters and page.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct RobotQuery {
    pub online: Option<bool>,
    pub mode: Option<proto::Mode>,
    pub limit: Option<usize>,
    pub after: Option<String>,
}

const ROBOT_QUERY_KEYS: [&str; 4] = ["online", "mode", "limit", "after"];

impl RobotQuery {
    /// From `?online=&mode=&limit=&after=`; a mistake is a 400 or 422 that names it.
    pub fn parse(uri: &axum::http::Uri) -> Result<RobotQuery, ApiError> {
        let params = query_params(uri, &ROBOT_QUERY_KEYS, "GET /robots")?;
        let mut query = RobotQuery::default();
        for (key, value) in params {
            match key.as_str() {
                "online" => {
                    query.online = Some(match value.as_str() {
                        "true" => true,
                        "false" => false,
                        _ => {
                            return Err(ApiError::out_of_range(
                                "online",
                                format!("must be true or false, got {value:?}"),
                            ))
                        }
                    })
                }
                "mode" => {
                    let mode = serde_json::from_value(serde_json::Value::String(value.clone()))
                        .map_err(|_| {
                            ApiError::out_of_range(
                                "mode",
                                format!(
                                    "must be one of {}, got {value:?}",
                                    proto::Mode::ALL.map(proto::Mode::name).join(", ")
                                ),
                            )
                        })?;
                    query.mode = Some(mode);
                }
                "limit" => {
                    let limit = value
                        .parse::<usize>()
                        .ok()
                        .filter(|n| (1..=crate::fleet::MAX_ROBOTS).contains(n))
                        .ok_or_else(|| {
                            ApiError::out_of_range(
                                "limit",
                                format!("must be 1 to {}, got {value:?}", crate::fleet::MAX_ROBOTS),
                            )
                        })?;
                    query.limit = Some(limit);
                }
                "after" => {
                    if !proto::keys::is_valid_view_id(&value) {
                        return Err(ApiError::out_of_range(
                            "after",
                            format!("must be a robot id: {}", proto::keys::VIEW_ID_RULE),
                        ));
                    }
                    query.after = Some(value);
                }
                // `query_params` lets through only the keys above.
                _ => {}
            }
        }
        Ok(query)
    }

    fn admits(&self, robot: &RobotView) -> bool {
        self.online.is_none_or(|online| robot.online == online)
            && self
                .mode
                .is_none_or(|mode| robot.state.as_ref().is_some_and(|s| s.mode == mode))
            && self
                .after
                .as_deref()
                .is_none_or(|after| robot.id.as_str() > after)
    }
}

#[utoipa::path(
    get,
    path = "/robots",
    operation_id = "list_robots",
    tag = "robots",
    params(
        ("online" = Option<bool>, Query, description = "Only robots online (true) or offline (false)"),
        ("mode" = Option<proto::Mode>, Query, description = "Only robots whose last state is in this mode"),
        ("limit" = Option<usize>, Query, description = "At most this many (1 to 2048); a `Link: <…>; rel=\"next\"` header gives the next page"),
        ("after" = Option<String>, Query, description = "Only ids after this one (the last id of the page before)"),
    ),
    responses(
        (status = 200, description = "The robots seen, sorted by id, filtered and paged", body = Vec<RobotView>,
            headers(("link" = String, description = "The next page, when there is one (RFC 8288, rel=\"next\")"))),
        (status = 400, description = "An unknown query parameter, or one given twice (`malformed_query`)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "A filter out of range (`value_out_of_range`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn list(
    State(app): State<AppState>,
    uri: axum::http::Uri,
) -> Result<axum::response::Response, ApiError> {
    use axum::response::IntoResponse;
    let query = RobotQuery::parse(&uri)?;
    let mut robots: Vec<RobotView> = app
        .fleet
        .list()
        .into_iter()
        .filter(|r| query.admits(r))
        .collect();
    let more = query.limit.is_some_and(|limit| robots.len() > limit);
    if let Some(limit) = query.limit {
        robots.truncate(limit);
    }
    let mut response = Json(&robots).into_response();
    if let (true, Some(last)) = (more, robots.last()) {
        let mut next = format!(
            "/api/v1/robots?limit={}&after={}",
            query.limit.unwrap_or(0),
            last.id
        );
        if let Some(online) = query.online {
            next.push_str(&format!("&online={online}"));
        }
        if let Some(mode) = query.mode.and_then(|m| serde_json::to_value(m).ok()) {
            next.push_str(&format!("&mode={}", mode.as_str().unwrap_or_default()));
        }
        if let Ok(value) = format!("<{next}>; rel=\"next\"").parse() {
            response
                .headers_mut()
                .insert(axum::http::header::LINK, value);
        }
    }
    Ok(response)
}

/// `GET /fleet/summary`.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[schema(example = json!({"robots": 3, "online": 2, "offline": 1, "by_mode": {"idle": 1, "identifying": 0, "tracking": 1, "limiting": 0, "failsafe": 0, "fault": 0}}))]
pub struct FleetSummary {
    pub robots: usize,
    pub online: usize,
    pub offline: usize,
    /// Online robots by the mode of their last state (every mode, zeros included).
    pub by_mode: std::collections::BTreeMap<String, usize>,
}

#[utoipa::path(
    get,
    path = "/fleet/summary",
    operation_id = "fleet_summary",
    tag = "robots",
    responses(
        (status = 200, description = "How many robots, and in which modes", body = FleetSummary),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn summary(State(app): State<AppState>) -> Json<FleetSummary> {
    let robots = app.fleet.list();
    let mut by_mode: std::collections::BTreeMap<String, usize> = proto::Mode::ALL
        .into_iter()
        .map(|m| (m.name().to_owned(), 0))
        .collect();
    let online: Vec<&RobotView> = robots.iter().filter(|r| r.online).collect();
    for robot in &online {
        let mode = robot.state.as_ref().map_or(proto::Mode::Idle, |s| s.mode);
        *by_mode.entry(mode.name().to_owned()).or_default() += 1;
    }
    Json(FleetSummary {
        robots: robots.len(),
        online: online.len(),
        offline: robots.len() - online.len(),
        by_mode,
    })
}

#[utoipa::path(
    get,
    path = "/robots/{id}",
    operation_id = "get_robot",
    tag = "robots",
    params(("id" = String, Path, description = "The robot's id", example = "r1")),
    responses(
        (status = 200, description = "The robot and its latest state", body = RobotView),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No robot with this id has been seen (`unknown_robot`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn get(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<RobotView>, ApiError> {
    app.fleet
        .get(&id)
        .map(Json)
        .ok_or_else(|| ApiError::unknown_robot(&id))
}

#[utoipa::path(
    get,
    path = "/robots/{id}/events",
    operation_id = "robot_events",
    tag = "robots",
    params(("id" = String, Path, description = "The robot's id", example = "r1")),
    responses(
        (status = 200, description = "The robot's last 200 events, oldest first", body = Vec<Event>),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No robot with this id has been seen (`unknown_robot`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn events(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Vec<Event>>, ApiError> {
    app.fleet
        .events(&id)
        .map(Json)
        .ok_or_else(|| ApiError::unknown_robot(&id))
}

#[utoipa::path(
    post,
    path = "/robots/{id}/command",
    operation_id = "command_robot",
    tag = "robots",
    params(("id" = String, Path, description = "The robot's id", example = "r1")),
    request_body(content = DriveBody, description = "Where and how fast"),
    responses(
        (status = 200, description = "The robot's ack (it may reject, saying why)", body = AckView),
        (status = 400, description = "Not JSON, or a field missing or mistyped (`malformed_body`); or a drive with a query parameter, which this route takes none of (`malformed_query`; a stop is carried out whatever its query)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No robot with this id has been seen (`unknown_robot`)", body = crate::api::openapi::ErrorBody),
        (status = 413, description = "The body is over 4 KiB (`body_too_large`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "A value out of range, the message starting with the field (`value_out_of_range`); or the robot refused a drive beyond its travel limits (`outside_travel_limits`)", body = crate::api::openapi::ErrorBody),
        (status = 429, description = "Too many commands on this connection or token (`rate_limited`)", body = crate::api::openapi::ErrorBody, headers(("Retry-After" = u32, description = "Seconds until a command may be sent again"))),
        (status = 502, description = "Zenoh failed or the ack was unreadable (`link_error`)", body = crate::api::openapi::ErrorBody),
        (status = 503, description = "The robot is offline (`robot_offline`)", body = crate::api::openapi::ErrorBody),
        (status = 504, description = "No ack within the ack timeout, or the robot took no command (`no_ack`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn command(
    State(app): State<AppState>,
    Path(id): Path<String>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    Extension(connection): Extension<Arc<Connection>>,
    (method, uri, route): (Method, Uri, MatchedPath),
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<AckView>, ApiError> {
    let body = body.map_err(body_error)?;
    let kind = parse_drive(&body)?;
    // A drive's query would be dropped without a word; a stop is carried out all the same.
    if !kind.is_stop() {
        if let Some(refusal) = super::unasked::refusal(&method, &uri, Some(&route)) {
            return Err(refusal);
        }
    }
    rate_limit(&app, &connection, kind)?;
    send(&app, &id, kind, &client.to_string()).await.map(Json)
}

/// Never rate-limited: a teleop system's first duty is the stop.
#[utoipa::path(
    post,
    path = "/robots/{id}/stop",
    operation_id = "stop_robot",
    tag = "robots",
    params(("id" = String, Path, description = "The robot's id", example = "r1")),
    responses(
        (status = 200, description = "The robot's ack; a live robot always accepts a stop", body = AckView),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No robot with this id has been seen (`unknown_robot`)", body = crate::api::openapi::ErrorBody),
        (status = 502, description = "Zenoh failed or the ack was unreadable (`link_error`)", body = crate::api::openapi::ErrorBody),
        (status = 503, description = "The robot is offline (`robot_offline`)", body = crate::api::openapi::ErrorBody),
        (status = 504, description = "No ack within the ack timeout, or the robot took no command (`no_ack`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn stop(
    State(app): State<AppState>,
    Path(id): Path<String>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
) -> Result<Json<AckView>, ApiError> {
    send(&app, &id, CommandKind::Stop, &client.to_string())
        .await
        .map(Json)
}

/// Makes where the robot stands position 0: its travel limits count from here.
#[utoipa::path(
    post,
    path = "/robots/{id}/zero",
    operation_id = "zero_robot_position",
    tag = "robots",
    params(("id" = String, Path, description = "The robot's id", example = "r1")),
    responses(
        (status = 400, description = "A body, which this route takes none of (`malformed_body`; an empty body or `{}` is none)", body = crate::api::openapi::ErrorBody),
        (status = 200, description = "The robot's ack", body = AckView),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No robot with this id has been seen (`unknown_robot`)", body = crate::api::openapi::ErrorBody),
        (status = 429, description = "Too many commands on this connection or token (`rate_limited`)", body = crate::api::openapi::ErrorBody, headers(("Retry-After" = u32, description = "Seconds until a command may be sent again"))),
        (status = 502, description = "Zenoh failed or the ack was unreadable (`link_error`)", body = crate::api::openapi::ErrorBody),
        (status = 503, description = "The robot is offline (`robot_offline`)", body = crate::api::openapi::ErrorBody),
        (status = 504, description = "No ack within the ack timeout, or the robot took no command (`no_ack`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn zero(
    State(app): State<AppState>,
    Path(id): Path<String>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    Extension(connection): Extension<Arc<Connection>>,
    (method, route): (Method, MatchedPath),
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<AckView>, ApiError> {
    super::unasked::no_body(&method, &route, body)?;
    let kind = CommandKind::ZeroPosition;
    rate_limit(&app, &connection, kind)?;
    send(&app, &id, kind, &client.to_string()).await.map(Json)
}

/// The connection's and the token's buckets; stops pass untouched.
pub fn rate_limit(
    app: &AppState,
    connection: &Connection,
    kind: CommandKind,
) -> Result<(), ApiError> {
    if kind.is_stop() || app.limiter.allow(&connection.commands, Instant::now()) {
        Ok(())
    } else {
        app.metrics.command(CommandOutcome::RateLimited);
        Err(ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            crate::api::error::RATE_LIMITED,
            "too many commands on this connection or with this token; slow down (stops are never limited)",
        ))
    }
}

pub(crate) fn body_error(rejection: BytesRejection) -> ApiError {
    if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::body_too_large()
    } else {
        ApiError::malformed(rejection.body_text())
    }
}

/// What a drive's JSON object may hold (`until` optional).
const DRIVE_KEYS: [&str; 3] = ["direction", "speed", "until"];

/// `{"direction":"forward"|"reverse","speed":0.0..1.0[,"until":…]}`: malformed JSON,
/// missing, mistyped or unknown fields are 400; values out of range are 422 naming the
/// field.
pub fn parse_drive(body: &[u8]) -> Result<CommandKind, ApiError> {
    use super::strict_json::{from_slice, StrictJsonError};
    let value = from_slice(body).map_err(|e| match e {
        StrictJsonError::NotJson(e) => ApiError::malformed(format!("the body is not JSON: {e}")),
        twice @ StrictJsonError::KeyGivenTwice(_) => ApiError::malformed(twice.to_string()),
    })?;
    parse_drive_value(&value, &[])
}

/// A drive from a JSON object holding [`DRIVE_KEYS`] and the caller's `envelope` keys
/// (a WebSocket message's `type` and `robot_id`). Any other key is refused, not
/// ignored: a misspelt `until` would otherwise drive on without its goal.
pub fn parse_drive_value(
    value: &serde_json::Value,
    envelope: &[&str],
) -> Result<CommandKind, ApiError> {
    let object = value
        .as_object()
        .ok_or_else(|| ApiError::malformed("the body must be a JSON object"))?;
    if let Some(unknown) = object
        .keys()
        .find(|key| !DRIVE_KEYS.contains(&key.as_str()) && !envelope.contains(&key.as_str()))
    {
        let expected: Vec<&str> = envelope.iter().chain(&DRIVE_KEYS).copied().collect();
        return Err(ApiError::malformed(format!(
            "unknown field {}; a drive takes {}",
            quoted_in_part(unknown),
            expected.join(", ")
        )));
    }
    let direction = object
        .get("direction")
        .ok_or_else(|| ApiError::malformed("missing field \"direction\""))?
        .as_str()
        .ok_or_else(|| ApiError::malformed("\"direction\" must be a string"))?;
    let direction = match direction {
        "forward" => DriveDirection::Forward,
        "reverse" => DriveDirection::Reverse,
        other => {
            return Err(ApiError::out_of_range(
                "direction",
                format!("must be \"forward\" or \"reverse\", got {other:?}"),
            ))
        }
    };
    let speed = object
        .get("speed")
        .ok_or_else(|| ApiError::malformed("missing field \"speed\""))?
        .as_f64()
        .ok_or_else(|| ApiError::malformed("\"speed\" must be a number"))?;
    if !(0.0..=1.0).contains(&speed) {
        return Err(ApiError::out_of_range(
            "speed",
            format!("must be between 0.0 and 1.0, got {speed:?}"),
        ));
    }
    let until = object.get("until").map(parse_until).transpose()?;
    Ok(DriveBody {
        direction,
        speed,
        until,
    }
    .into())
}

/// The error for a command to a robot the fleet has never seen, counted as `offline`;
/// `None` for a known robot.
pub fn unknown_robot(app: &AppState, id: &str) -> Option<ApiError> {
    app.fleet
        .online(id)
        .is_none()
        .then(|| refuse_unknown(app, id))
}

fn refuse_unknown(app: &AppState, id: &str) -> ApiError {
    app.metrics.command(CommandOutcome::Offline);
    ApiError::unknown_robot(id)
}

/// Sends `kind` to robot `id` for `client`, waits for the ack, and archives both.
pub async fn send(
    app: &AppState,
    id: &str,
    kind: CommandKind,
    client: &str,
) -> Result<AckView, ApiError> {
    match app.fleet.online(id) {
        None => return Err(refuse_unknown(app, id)),
        Some(false) => {
            app.metrics.command(CommandOutcome::Offline);
            return Err(ApiError::robot_offline(id));
        }
        Some(true) => {}
    }
    let sent = unix_ns();
    let started = Instant::now();
    let outcome = app.link.command(id, kind).await;
    app.metrics.command(match &outcome {
        Ok(ack) => {
            app.metrics.command_latency(started.elapsed());
            match ack.result {
                AckResult::Accepted => CommandOutcome::Accepted,
                AckResult::Rejected => CommandOutcome::Rejected,
            }
        }
        Err(CommandError::NoAck(..) | CommandError::Unanswered(..)) => CommandOutcome::Timeout,
        Err(_) => CommandOutcome::LinkError,
    });
    // Archived by the ingest thread, like everything else: a mission split must never
    // run inside a request.
    app.link.ingest(crate::ingest::Inbound::Command {
        robot: id.into(),
        received_ns: unix_ns(),
        sent_ns: sent,
        record: command_record(app, kind, client, &outcome),
    });
    match outcome {
        // The fence is the robot's answer, not a fault of the request: 422 with the
        // robot's reason, as for any value the drive cannot take.
        Ok(ack) if ack.refusal == Some(proto::Refusal::OutsideTravelLimits) => Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "outside_travel_limits",
            ack.reason
                .unwrap_or_else(|| "the drive would leave the travel limits".into()),
        )),
        Ok(ack) => Ok(AckView {
            command_id: ack.command_id,
            result: ack.result,
            reason: ack.reason,
            refusal: ack.refusal,
        }),
        Err(e @ (CommandError::NoAck(..) | CommandError::Unanswered(..))) => Err(ApiError::new(
            StatusCode::GATEWAY_TIMEOUT,
            "no_ack",
            e.to_string(),
        )),
        Err(e) => Err(ApiError::new(
            StatusCode::BAD_GATEWAY,
            "link_error",
            e.to_string(),
        )),
    }
}

/// The snake_case name serde gives a unit enum value.
fn wire_name<T: Serialize>(value: T) -> Option<String> {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
}

fn command_record(
    app: &AppState,
    kind: CommandKind,
    client: &str,
    outcome: &Result<proto::Ack, CommandError>,
) -> CommandRecord {
    let (command_id, result, reason) = match outcome {
        Ok(ack) => (
            ack.command_id,
            wire_name(ack.result).unwrap_or_default(),
            ack.reason.clone(),
        ),
        Err(e) => (0, "no_ack".to_owned(), Some(e.to_string())),
    };
    let (kind_name, direction, speed, until) = match kind {
        CommandKind::Stop => ("stop", None, None, None),
        CommandKind::ZeroPosition => ("zero", None, None, None),
        CommandKind::Drive { direction, speed } => {
            ("drive", wire_name(direction), Some(speed), None)
        }
        CommandKind::DriveUntil {
            direction,
            speed,
            until,
        } => ("drive", wire_name(direction), Some(speed), Some(until)),
    };
    CommandRecord {
        command_id,
        station_id: app.link.station_id().to_owned(),
        client: client.to_owned(),
        kind: kind_name.to_owned(),
        direction,
        speed,
        result,
        reason,
        until,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// JSON-ish text: mostly well-formed objects with the right and wrong keys and
    /// values, some plain garbage.
    fn drive_bodies() -> impl Strategy<Value = String> {
        let value = prop_oneof![
            any::<f64>().prop_map(|v| serde_json::json!(v).to_string()),
            Just("1e400".to_owned()),
            Just("-0".to_owned()),
            "[a-z]{0,8}".prop_map(|s| format!("{s:?}")),
            Just("null".to_owned()),
            Just("[]".to_owned()),
            Just("{}".to_owned()),
            Just(r#"{"distance_m":1.5}"#.to_owned()),
            Just(r#"{"duration_s":-2}"#.to_owned()),
            Just(r#"{"furlongs":1}"#.to_owned()),
        ];
        let key = prop_oneof![
            Just("direction".to_owned()),
            Just("speed".to_owned()),
            Just("until".to_owned()),
            Just("type".to_owned()),
            "[a-z_]{0,10}",
        ];
        prop_oneof![
            proptest::collection::vec((key, value), 0..5).prop_map(|pairs| {
                let fields: Vec<String> = pairs.iter().map(|(k, v)| format!("{k:?}:{v}")).collect();
                format!("{{{}}}", fields.join(","))
            }),
            ".{0,64}",
        ]
    }

    proptest! {
        #[test]
        fn any_body_is_a_command_or_a_400_or_422(body in drive_bodies()) {
            match parse_drive(body.as_bytes()) {
                Ok(CommandKind::Drive { speed, .. }) => prop_assert!((0.0..=1.0).contains(&speed)),
                Ok(CommandKind::DriveUntil { speed, until, .. }) => {
                    prop_assert!((0.0..=1.0).contains(&speed));
                    let value = match until {
                        proto::Goal::DistanceM(v) | proto::Goal::DurationS(v) => v,
                    };
                    prop_assert!(value > 0.0 && value.is_finite(), "{body}");
                }
                Ok(other) => prop_assert!(false, "a body never parses as {other:?}"),
                Err(e) => prop_assert!(
                    e.status == StatusCode::BAD_REQUEST || e.status == StatusCode::UNPROCESSABLE_ENTITY,
                    "{} for {body}", e.status
                ),
            }
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
            let _ = parse_drive(&bytes);
        }
    }

    #[test]
    fn bodies_map_to_the_contract_statuses() {
        let status = |body: &str| {
            parse_drive(body.as_bytes())
                .map(|_| ())
                .map_err(|e| (e.status, e.message))
        };
        assert!(status(r#"{"direction":"forward","speed":0.5}"#).is_ok());
        assert_eq!(status("{nope").unwrap_err().0, StatusCode::BAD_REQUEST);
        assert_eq!(
            status(r#"{"speed":0.5}"#).unwrap_err().0,
            StatusCode::BAD_REQUEST
        );
        assert_eq!(
            status(r#"{"direction":"forward","speed":"fast"}"#)
                .unwrap_err()
                .0,
            StatusCode::BAD_REQUEST
        );
        let (code, message) = status(r#"{"direction":"forward","speed":1.5}"#).unwrap_err();
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(message.starts_with("speed:"), "{message}");
        let (code, message) = status(r#"{"direction":"sideways","speed":0.5}"#).unwrap_err();
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(message.starts_with("direction:"), "{message}");
    }

    #[test]
    fn a_goal_is_one_of_distance_or_duration_within_range() {
        let parse = |body: &str| parse_drive(body.as_bytes()).map_err(|e| (e.status, e.message));
        assert_eq!(
            parse(r#"{"direction":"forward","speed":0.5,"until":{"distance_m":1.5}}"#).unwrap(),
            CommandKind::DriveUntil {
                direction: Direction::Forward,
                speed: 0.5,
                until: proto::Goal::DistanceM(1.5)
            }
        );
        assert_eq!(
            parse(r#"{"direction":"reverse","speed":1,"until":{"duration_s":3}}"#).unwrap(),
            CommandKind::DriveUntil {
                direction: Direction::Reverse,
                speed: 1.0,
                until: proto::Goal::DurationS(3.0)
            }
        );
        let (code, message) =
            parse(r#"{"direction":"forward","speed":0.5,"until":{"distance_m":0}}"#).unwrap_err();
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(message.starts_with("until.distance_m:"), "{message}");
        for malformed in [
            r#"{"direction":"forward","speed":0.5,"until":{}}"#,
            r#"{"direction":"forward","speed":0.5,"until":{"distance_m":1,"duration_s":1}}"#,
            r#"{"direction":"forward","speed":0.5,"until":{"miles":1}}"#,
            r#"{"direction":"forward","speed":0.5,"until":{"distance_m":"far"}}"#,
            r#"{"direction":"forward","speed":0.5,"until":3}"#,
            r#"{"direction":"forward","speed":0.5,"untill":{"distance_m":1}}"#,
            r#"{"direction":"forward","speed":0.5,"type":"command"}"#,
        ] {
            assert_eq!(
                parse(malformed).unwrap_err().0,
                StatusCode::BAD_REQUEST,
                "{malformed}"
            );
        }
    }
}
