#!/usr/bin/env bash
# Start a PostgreSQL server on loopback for the tuning tests and print the variables to export.
# Debian's postgresql package; installed here when missing. Prints nothing if it cannot start one.
set -uo pipefail
if ! command -v pg_ctlcluster >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql) >/dev/null 2>&1 || exit 0
fi
version=$(ls /etc/postgresql 2>/dev/null | sort -n | tail -1)
[ -n "$version" ] || exit 0
pg_ctlcluster "$version" main start >/dev/null 2>&1 || true
for _ in $(seq 1 30); do pg_isready -q -h 127.0.0.1 && break; sleep 1; done
pg_isready -q -h 127.0.0.1 || exit 0
psql_as_postgres() { su postgres -c "psql -qtAc \"$1\""; }
[ "$(psql_as_postgres "SELECT 1 FROM pg_roles WHERE rolname='uav'")" = 1 ] || psql_as_postgres "CREATE USER uav WITH PASSWORD 'uav-ci'" >/dev/null
[ "$(psql_as_postgres "SELECT 1 FROM pg_database WHERE datname='uav_tuning'")" = 1 ] || su postgres -c "createdb -O uav uav_tuning"
echo "export UAV_MARL_TEST_POSTGRES=postgresql+psycopg2://uav@127.0.0.1:5432/uav_tuning"
echo "export UAV_MARL_DB_PASSWORD=uav-ci"
