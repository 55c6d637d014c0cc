apiVersion: apps/v1
kind: Deployment
metadata:
  name: handpose
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: handpose}
spec:
  replicas: 1
  strategy: {type: RollingUpdate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: handpose}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: handpose}
    spec:
      # the image's unprivileged user; files on the volumes belong to its group
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: handpose
          image: bikvil/handpose:0.1.0
          imagePullPolicy: IfNotPresent
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {memory: 2Gi}
          args: ["python", "-m", "bikvil_handpose"]
          env:
            - {name: BIKVIL_SERVICE, value: handpose}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tls/bikvil-router.bikvil.svc.cluster.local:7447"}
            # TLS with mutual authentication as handpose (Secret bikvil-certs-handpose, deploy/k8s/secrets.sh)
            - {name: BIKVIL_TLS_DIR, value: /certs}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
            - {name: tmp, mountPath: /tmp}
            - {name: scratch, mountPath: /data}
      volumes:
        - name: certs
          secret: {secretName: bikvil-certs-handpose, defaultMode: 0440}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
        - name: scratch
          emptyDir: {}
