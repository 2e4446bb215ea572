"""Makes an SROS 2 keystore for the DDS Security tests (tests/ros2.rs), the way `ros2 security
create_keystore` and `create_enclave` lay it out and sign it — with the same library sros2
uses (pyca/cryptography), not earshot's code: so what earshot loads was made independently.

    KEYSTORE/public/{identity_ca,permissions_ca}.cert.pem
    KEYSTORE/private/{identity_ca,permissions_ca}.key.pem
    KEYSTORE/enclaves/governance.{xml,p7s}
    KEYSTORE/enclaves/<enclave>/{cert,key,identity_ca.cert,permissions_ca.cert}.pem,
        governance.p7s, permissions.{xml,p7s}   (the CA certificates and the governance
        as relative symlinks, as sros2 makes them)

Two CAs (identity and permissions), EC P-256 keys, SHA-256 signatures, S/MIME detached
text signatures (DDS Security 1.1 §9.4.1.2). The governance admits no unauthenticated
participant and controls reads and writes on every topic; each enclave's permissions grant
exactly the DDS topics the spec lists.

A "forged" enclave has a genuine identity (the identity CA signed its certificate) but
permissions and governance signed by a CA of its own, which its permissions_ca.cert.pem
names: its own participant starts, and any participant of the real keystore refuses it.

Usage: make_keystore.py KEYSTORE DOMAIN SPEC_JSON
SPEC_JSON: {"/enclave": {"publish": ["rt/odom", ...], "subscribe": [...], "forged": false}, ...}
"""

import datetime
import json
import os
import sys

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.serialization import pkcs7
from cryptography.x509.oid import NameOID

NOW = datetime.datetime.now(datetime.timezone.utc)
NOT_BEFORE = NOW - datetime.timedelta(days=1)
NOT_AFTER = NOW + datetime.timedelta(days=3650)


def write(path, data):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(data)


def pem_key(key):
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def cert(subject_cn, key, issuer_cn, issuer_key, ca):
    b = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject_cn)]))
        .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer_cn)]))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(NOT_BEFORE)
        .not_valid_after(NOT_AFTER)
        .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
    )
    return b.sign(issuer_key, hashes.SHA256())


def sign(data, ca_cert, ca_key):
    return (
        pkcs7.PKCS7SignatureBuilder()
        .set_data(data)
        .add_signer(ca_cert, ca_key, hashes.SHA256())
        .sign(
            serialization.Encoding.SMIME,
            [pkcs7.PKCS7Options.DetachedSignature, pkcs7.PKCS7Options.Text],
        )
    )


def governance(domain):
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id>{domain}</id></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"""


def topics(names):
    return "".join(f"<topic>{t}</topic>" for t in names)


def permissions(enclave, domain, grant):
    fmt = "%Y-%m-%dT%H:%M:%S"
    rule = ""
    if grant.get("publish"):
        rule += f"<publish><topics>{topics(grant['publish'])}</topics></publish>"
    if grant.get("subscribe"):
        rule += f"<subscribe><topics>{topics(grant['subscribe'])}</topics></subscribe>"
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-Security/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{enclave}">
      <subject_name>CN={enclave}</subject_name>
      <validity>
        <not_before>{NOT_BEFORE.strftime(fmt)}</not_before>
        <not_after>{NOT_AFTER.strftime(fmt)}</not_after>
      </validity>
      <allow_rule>
        <domains><id>{domain}</id></domains>
        {rule}
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"""


def main(keystore, domain, spec):
    cas = {}
    for role in ("identity_ca", "permissions_ca"):
        key = ec.generate_private_key(ec.SECP256R1())
        c = cert(f"earshot test {role}", key, f"earshot test {role}", key, True)
        write(f"{keystore}/private/{role}.key.pem", pem_key(key))
        write(f"{keystore}/public/{role}.cert.pem", c.public_bytes(serialization.Encoding.PEM))
        cas[role] = (c, key)
    pc, pk = cas["permissions_ca"]
    gov = governance(domain).encode()
    write(f"{keystore}/enclaves/governance.xml", gov)
    write(f"{keystore}/enclaves/governance.p7s", sign(gov, pc, pk))
    ic, ik = cas["identity_ca"]
    for enclave, grant in spec.items():
        d = os.path.join(keystore, "enclaves", enclave.strip("/"))
        key = ec.generate_private_key(ec.SECP256R1())
        c = cert(enclave, key, "earshot test identity_ca", ik, False)
        write(f"{d}/key.pem", pem_key(key))
        write(f"{d}/cert.pem", c.public_bytes(serialization.Encoding.PEM))
        perms = permissions(enclave, domain, grant).encode()
        write(f"{d}/permissions.xml", perms)
        links = {"identity_ca.cert.pem": os.path.join(keystore, "public/identity_ca.cert.pem")}
        if grant.get("forged"):
            rk = ec.generate_private_key(ec.SECP256R1())
            rc = cert("earshot test permissions_ca", rk, "earshot test permissions_ca", rk, True)
            write(f"{d}/permissions_ca.cert.pem", rc.public_bytes(serialization.Encoding.PEM))
            write(f"{d}/permissions.p7s", sign(perms, rc, rk))
            write(f"{d}/governance.p7s", sign(gov, rc, rk))
        else:
            write(f"{d}/permissions.p7s", sign(perms, pc, pk))
            links["permissions_ca.cert.pem"] = os.path.join(keystore, "public/permissions_ca.cert.pem")
            links["governance.p7s"] = os.path.join(keystore, "enclaves/governance.p7s")
        for name, target in links.items():
            os.symlink(os.path.relpath(target, d), os.path.join(d, name))


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    main(sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3]))
