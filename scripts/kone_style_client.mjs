// A client that talks to the elevator API the way KONE's published Elevator Call API 2.0
// examples do (konecorp/kone-api-examples: token by client credentials with the scopes
// joined by spaces and form-encoded, `ws` with subprotocol `koneapi`, string uuid request
// ids for sessions and config, a numeric `request_id` in the call, `data.session_id` read
// from every frame, call_state subscriptions made after the call). Written for storey's
// tests (our code, not theirs); only the `ws` package from npm, as the examples use.
//
//   npm install --prefix /tmp/storey-node ws@8
//   STOREY_NODE_DIR=/tmp/storey-node API_HOSTNAME=127.0.0.1:8081 CLIENT_ID=storey \
//     CLIENT_SECRET=… BUILDING_ID=storey node scripts/kone_style_client.mjs
//
// Exits 0 once the call is `served` and prints one JSON line per received frame.
// RESUBSCRIBE=every-event subscribes again on every frame that names the call, as KONE's
// published example client does (no guard): the server must not answer that with the
// states already sent, or the two loop and the call never advances.
import { randomUUID } from 'node:crypto'
import { createRequire } from 'node:module'

// `ws` from the folder where `npm install ws` ran (STOREY_NODE_DIR), else from beside us.
const require = createRequire(`${process.env.STOREY_NODE_DIR || '.'}/package.json`)
const WebSocket = require('ws')

const host = process.env.API_HOSTNAME
const building = process.env.BUILDING_ID
const tokenUrl = `http://${host}/api/v2/oauth2/token`
const wsUrl = `ws://${host}/stream-v2`
const fail = (why) => {
  console.error(`kone-style client: ${why}`)
  process.exit(1)
}
setTimeout(() => fail('not served within 60 s'), 60000).unref()

const basic = Buffer.from(`${process.env.CLIENT_ID}:${process.env.CLIENT_SECRET}`).toString('base64')
const scope = ['application/inventory', `callgiving/group:${building}:1`].join(' ')
const res = await fetch(tokenUrl, {
  method: 'POST',
  headers: { Authorization: `Basic ${basic}`, 'Content-Type': 'application/x-www-form-urlencoded' },
  // querystring.stringify encodes the space as %20 (URLSearchParams would use +).
  body: `grant_type=client_credentials&scope=${encodeURIComponent(scope)}`,
})
if (res.status !== 200) fail(`token: HTTP ${res.status} ${await res.text()}`)
const { access_token: token } = await res.json()

const ws = new WebSocket(`${wsUrl}?accessToken=${token}`, 'koneapi')
await new Promise((resolve, reject) => {
  ws.on('open', resolve)
  ws.on('unexpected-response', (_req, r) => reject(new Error(`handshake ${r.statusCode}`)))
  ws.on('error', reject)
}).catch((e) => fail(e.message))
if (ws.protocol !== 'koneapi') fail(`subprotocol ${ws.protocol}`)

const waiting = new Map()
const subscribed = new Set()
let served = false
const targetBuildingId = `building:${building}`
const send = (o) => ws.send(JSON.stringify(o))
const waitForResponse = (requestId) =>
  new Promise((resolve, reject) => waiting.set(String(requestId), { resolve, reject }))

ws.on('message', (raw) => {
  const m = JSON.parse(raw)
  console.log(JSON.stringify(m))
  // The examples match responses by type and requestId...
  if ((m.type === 'ok' || m.type === 'error') && waiting.has(String(m.requestId))) {
    const w = waiting.get(String(m.requestId))
    waiting.delete(String(m.requestId))
    m.type === 'ok' ? w.resolve(m) : w.reject(new Error(`${m.statusCode} ${m.message}`))
  }
  if (m.type === 'common-api' && m.callType === 'config' && waiting.has('config')) {
    waiting.get('config').resolve(m)
    waiting.delete('config')
  }
  // ...and read data.session_id from every frame without a guard on `data`.
  const sid = m.data.session_id
  if (sid && (process.env.RESUBSCRIBE === 'every-event' || !subscribed.has(sid))) {
    subscribed.add(sid)
    send({
      type: 'site-monitoring',
      requestId: randomUUID(),
      buildingId: targetBuildingId,
      callType: 'monitor',
      groupId: '1',
      payload: {
        sub: 'KoneStyleClient',
        duration: 300,
        subtopics: ['being_allocated', 'being_served', 'served_soon', 'served'].map((s) => `call_state/${sid}/${s}`),
      },
    })
  }
  if (m.subtopic && m.subtopic.endsWith('/served')) {
    served = true
    ws.close()
  }
})
ws.on('close', () => process.exit(served ? 0 : 1))

const session = { type: 'create-session', requestId: randomUUID() }
send(session)
const s = await waitForResponse(session.requestId).catch((e) => fail(`create-session: ${e.message}`))
if (!s.data.sessionId) fail('no sessionId')

const config = { type: 'common-api', buildingId: targetBuildingId, callType: 'config', groupId: '1', requestId: randomUUID() }
send(config)
const cfg = await new Promise((resolve) => waiting.set('config', { resolve }))
const areas = cfg.data.destinations.map((d) => d.area_id)
if (!areas.includes(5000) || !areas.includes(3000)) fail(`config lacks areas 5000 and 3000: ${areas}`)

// The destination call of KONE's elevator-call-2 example: from 5000 to 3000, action 3, terminal 2.
send({
  type: 'lift-call-api-v2',
  buildingId: targetBuildingId,
  callType: 'action',
  groupId: '1',
  payload: {
    request_id: Math.floor(Math.random() * 1000000000),
    area: 5000,
    time: '2020-10-10T07:17:33.298515Z',
    terminal: 2,
    call: { action: 3, destination: 3000 },
  },
})
